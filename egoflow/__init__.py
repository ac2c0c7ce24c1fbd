"""egoflow: scene flow = ego-motion + non-rigid residual, on permutohedral lattices."""

__version__ = "0.1.0"
