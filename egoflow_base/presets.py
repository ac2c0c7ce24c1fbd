"""Preset loading: ``configs/<kind>/<name>.yaml`` by name, or a user's YAML file by path, parsed, not validated.

Presets live in the repository's top-level ``configs/<kind>/<name>.yaml``; a wheel installs that folder as
``egoflow/configs`` (package data), so no top-level ``configs`` package is installed. A value with a ``/``
or a ``.yaml`` / ``.yml`` suffix is a path, anything else a preset name.
"""

from __future__ import annotations

import copy
import importlib.util
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import yaml

from egoflow_base.errors import ConfigError


def configs_root() -> Traversable:
    """The preset folder: ``egoflow/configs`` in an installed wheel, the repository's ``configs/`` otherwise.

    An editable install or a plain checkout has no ``egoflow/configs`` (the wheel's copy is made from the
    repository folder at build time), so it reads the folder beside the package.
    """
    # Found, not imported: the presets are egoflow's package data, but this layer never loads egoflow.
    spec = importlib.util.find_spec("egoflow")
    packaged = Path(spec.submodule_search_locations[0]) / "configs" if spec is not None else None
    if packaged is not None and packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parent.parent / "configs"


def _is_path(name: str) -> bool:
    return "/" in name or "\\" in name or name.endswith((".yaml", ".yml"))


def preset_names(kind: str) -> list[str]:
    """Names of the presets of one kind (the YAML files in ``configs/<kind>/``)."""
    folder = configs_root().joinpath(kind)
    if not folder.is_dir():
        return []
    return sorted(p.name.rsplit(".", 1)[0] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _parse(text: str, where: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: not valid YAML ({' '.join(str(exc).split())})") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def preset_source(kind: str, name_or_path: str | Path) -> str:
    """How a preset is named in messages: the user's path, or ``configs/<kind>/<name>.yaml``."""
    name = str(name_or_path)
    return name if _is_path(name) else f"configs/{kind}/{name}.yaml"


def load_preset(kind: str, name_or_path: str | Path) -> dict[str, Any]:
    """The parsed YAML of preset ``configs/<kind>/<name>.yaml``, or of a user's file path (not validated)."""
    name = str(name_or_path)
    if _is_path(name):
        path = Path(name)
        if not path.is_file():
            raise ConfigError(f"{path}: no such file")
        return _parse(path.read_text(), str(path))
    resource = configs_root().joinpath(kind, f"{name}.yaml")
    if not resource.is_file():
        known = ", ".join(preset_names(kind)) or "none"
        raise ConfigError(f"unknown {kind} preset {name!r} (known: {known}; or give a .yaml path)")
    return _parse(resource.read_text(), preset_source(kind, name))


def deep_merge(base: dict, override: dict) -> dict:
    """``base`` with ``override`` merged in, recursively for nested mappings; neither is modified."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
