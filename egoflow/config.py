"""YAML configuration: presets shipped in the ``configs`` package, or a user's own file.

Presets are read through ``importlib.resources`` so they are found after a non-editable install
(they ship as package data); a value with a ``/`` or a ``.yaml`` / ``.yml`` suffix is a path.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from egoflow.models.widths import ModelConfig, model_config


class ConfigError(ValueError):
    """A preset that does not exist or a YAML file that cannot be used; the message names it."""


def _is_path(name: str) -> bool:
    return "/" in name or "\\" in name or name.endswith((".yaml", ".yml"))


def preset_names(kind: str) -> list[str]:
    """Names of the presets of one kind (the YAML files in ``configs/<kind>/``)."""
    folder = resources.files("configs").joinpath(kind)
    if not folder.is_dir():
        return []
    return sorted(p.name.rsplit(".", 1)[0] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _parse(text: str, where: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: not valid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def load_preset(kind: str, name_or_path: str) -> dict[str, Any]:
    """The parsed YAML of preset ``configs/<kind>/<name>.yaml``, or of a user's file path."""
    if _is_path(name_or_path):
        path = Path(name_or_path)
        if not path.is_file():
            raise ConfigError(f"{path}: no such file")
        return _parse(path.read_text(), str(path))
    resource = resources.files("configs").joinpath(kind, f"{name_or_path}.yaml")
    if not resource.is_file():
        known = ", ".join(preset_names(kind)) or "none"
        raise ConfigError(f"unknown {kind} preset {name_or_path!r} (known: {known}; or give a .yaml path)")
    return _parse(resource.read_text(), f"configs/{kind}/{name_or_path}.yaml")


def load_model_config(name_or_path: str | dict, **overrides: Any) -> ModelConfig:
    """A validated model config from a preset name (``paper``, ``w8``, ``tiny``), a YAML path or a dict.

    ``overrides`` replace top-level keys (e.g. ``variant="total"``, ``iters_eval=1``).
    """
    if isinstance(name_or_path, dict):
        raw, where = dict(name_or_path), "model config"
    else:
        raw, where = load_preset("model", name_or_path), name_or_path
    raw |= {k: v for k, v in overrides.items() if v is not None}
    try:
        return model_config(raw, name=Path(where).stem if isinstance(name_or_path, str) else "custom")
    except (ValueError, TypeError, AttributeError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc
