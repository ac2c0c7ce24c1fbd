"""egoflow: scene flow = ego-motion + non-rigid residual, on permutohedral lattices."""

__version__ = "0.1.0"

__all__ = ["load_model"]


def __getattr__(name: str):
    # `from egoflow import load_model` imports torch and the networks only when it is used, so
    # `import egoflow` (the CLI's version flag, the torch-free prep commands) stays light.
    if name == "load_model":
        from egoflow.api import load_model

        return load_model
    raise AttributeError(f"module 'egoflow' has no attribute {name!r}")
