"""The resolved run configuration: training defaults + a user's YAML + command-line options."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Optional

from egoflow.config import ConfigError, load_model_config, load_preset


def deep_merge(base: dict, override: dict) -> dict:
    """``base`` with ``override`` merged in, recursively for nested mappings; neither is modified."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def resolve_run_config(config_file: Optional[Path] = None, *, train: Optional[dict] = None,
                       data: Optional[dict] = None, model: Optional[str] = None,
                       model_overrides: Optional[dict] = None) -> dict[str, Any]:
    """Defaults (configs/train/default.yaml), then ``config_file``, then the explicit options (None = unset).

    The model section is resolved into the full width table, so the result alone rebuilds the network.
    """
    config = load_preset("train", "default")
    if config_file is not None:
        config = deep_merge(config, load_preset("train", str(config_file)))
    clean = lambda d: {k: v for k, v in (d or {}).items() if v is not None}  # noqa: E731
    config = deep_merge(config, {"train": clean(train), "data": clean(data)})
    model_source = model if model is not None else config.get("model", "paper")
    overrides = clean(model_overrides)
    if isinstance(model_source, dict) and "flow" not in model_source:
        # {preset: tiny, variant: total, iters_train: 5, ...}: a preset with overrides (the CLI's win)
        if "preset" not in model_source:
            raise ConfigError("model: give a preset name, a YAML path, a full width table or {preset: ..., ...}")
        overrides = {k: v for k, v in model_source.items() if k != "preset"} | overrides
        model_source = model_source["preset"]
    config["model"] = load_model_config(model_source, **overrides).to_dict()
    mode = config["train"]["mode"]
    if mode not in ("full", "hybrid", "self"):
        raise ConfigError(f"train.mode must be full, hybrid or self, not {mode!r}")
    return config
