"""Preset loading: ``configs/<kind>/<name>.yaml`` by name, or a user's YAML file by path, parsed, not validated.

Presets live in the repository's top-level ``configs/<kind>/<name>.yaml``; a wheel installs that folder as
``egoflow/configs`` (package data), so no top-level ``configs`` package is installed. A value with a ``/``
or a ``.yaml`` / ``.yml`` suffix is a path, anything else a preset name.

Experiment configs (kind ``experiments``) are of two folders: ``configs/recipes/NAME.yaml``, named ``NAME``,
which the wheel installs, and the studies' ``configs/studies/STUDY/ROW.yaml``, named ``studies/STUDY/ROW``,
which stay in the source tree (a name with a ``/`` that starts with ``studies/`` is such a name, not a path).
``configs/aliases.yaml`` maps the flat experiment names (``cpu-hybrid-k5``) to the study rows they stand for.
"""

from __future__ import annotations

import copy
import functools
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import yaml

from egoflow.base.errors import ConfigError
from egoflow.base.input_files import file_problem


def configs_root() -> Traversable:
    """The preset folder: ``egoflow/configs`` in an installed wheel, the repository's ``configs/`` otherwise.

    An editable install or a plain checkout has no ``egoflow/configs`` (the wheel's copy is made from the
    repository folder at build time), so it reads the folder beside the package.
    """
    egoflow_package = Path(__file__).resolve().parents[1]
    packaged = egoflow_package / "configs"
    return packaged if packaged.is_dir() else egoflow_package.parent / "configs"


EXPERIMENTS = "experiments"      # the kind whose names span configs/recipes/ and configs/studies/
RECIPES, STUDIES = "recipes", "studies"
STUDY_PLAN = "study.yaml"        # a study's plan for scripts/study.py, beside its rows: not a run config


def _is_path(name: str, kind: str = "") -> bool:
    if name.endswith((".yaml", ".yml")):
        return True
    if kind == EXPERIMENTS and name.startswith(f"{STUDIES}/") and ".." not in name.split("/"):
        return False
    return "/" in name or "\\" in name


def _yaml_names(folder: Traversable) -> list[str]:
    if not folder.is_dir():
        return []
    return sorted(p.name.rsplit(".", 1)[0] for p in folder.iterdir() if p.name.endswith(".yaml"))


def preset_names(kind: str) -> list[str]:
    """Names of the presets of one kind (the YAML files in ``configs/<kind>/``; experiments: the recipes'
    names and the study rows' ``studies/STUDY/ROW``, where the studies are there)."""
    if kind != EXPERIMENTS:
        return _yaml_names(configs_root().joinpath(kind))
    studies = configs_root().joinpath(STUDIES)
    rows = [f"{STUDIES}/{study.name}/{row}" for study in sorted(studies.iterdir(), key=lambda p: p.name)
            if study.is_dir() for row in _yaml_names(study) if f"{row}.yaml" != STUDY_PLAN] if studies.is_dir() else []
    return _yaml_names(configs_root().joinpath(RECIPES)) + rows


def experiment_aliases() -> dict[str, str]:
    """Flat experiment names -> the study rows they stand for (``configs/aliases.yaml``)."""
    return dict(_aliases(configs_root()))


@functools.lru_cache(maxsize=4)
def _aliases(root: Traversable) -> tuple[tuple[str, str], ...]:
    # Read once per preset folder: every experiment name is looked up in it, several times per config.
    resource = root.joinpath("aliases.yaml")
    return tuple(_parse(resource.read_text(), "configs/aliases.yaml").items()) if resource.is_file() else ()


def experiment_name(name: str) -> str:
    """The name experiment ``name`` stands for: itself, or what ``configs/aliases.yaml`` maps it to."""
    return dict(_aliases(configs_root())).get(name, name)


def has_preset(kind: str, name: str) -> bool:
    """Whether ``name`` (not a path) names a preset of ``kind`` here, an experiment alias included."""
    return _resource(kind, name).is_file()


def _resource(kind: str, name: str) -> Traversable:
    if kind != EXPERIMENTS:
        return configs_root().joinpath(kind, f"{name}.yaml")
    name = experiment_name(name)
    if name.startswith(f"{STUDIES}/"):
        return configs_root().joinpath(*name.split("/")[:-1], f"{name.rsplit('/', 1)[1]}.yaml")
    return configs_root().joinpath(RECIPES, f"{name}.yaml")


def _read_text(path: Path) -> str:
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start} is not UTF-8); save it as UTF-8") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None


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
    if _is_path(name, kind):
        return name
    if kind != EXPERIMENTS:
        return f"configs/{kind}/{name}.yaml"
    name = experiment_name(name)
    return f"configs/{name}.yaml" if name.startswith(f"{STUDIES}/") else f"configs/{RECIPES}/{name}.yaml"


def load_preset(kind: str, name_or_path: str | Path) -> dict[str, Any]:
    """The parsed YAML of preset ``configs/<kind>/<name>.yaml``, or of a user's file path (not validated)."""
    name = str(name_or_path)
    if _is_path(name, kind):
        path = Path(name)
        problem = file_problem(path)
        if problem:
            raise ConfigError(f"{path}: {problem}")
        return _parse(_read_text(path), str(path))
    resource = _resource(kind, name)
    if not resource.is_file():
        raise ConfigError(unknown_preset(kind, name))
    return _parse(resource.read_text(), preset_source(kind, name))


def unknown_preset(kind: str, name: str) -> str:
    """The message for a preset name that names nothing here. A folder or a file without a YAML suffix is
    said to be one, since only a name with a ``/`` or a ``.yaml`` suffix is read as a path."""
    if Path(name).is_dir():
        return f"{name}: is a folder, not a YAML file (and no {kind} preset has that name)"
    if Path(name).exists():
        return f"{name}: not a .yaml / .yml file name, so read as a {kind} preset name, which is unknown " \
               f"(rename it NAME.yaml, or give ./{name} if it is YAML)"
    if kind == EXPERIMENTS and experiment_name(name).startswith(f"{STUDIES}/") \
            and not configs_root().joinpath(STUDIES).is_dir():
        return (f"{name!r} is the study config {experiment_name(name)}, which is read from a source checkout's "
                "configs/studies/ (an installed egoflow has the recipes only)")
    known = ", ".join(preset_names(kind)) or "none"
    return f"unknown {kind} preset {name!r} (known: {known}; or give a .yaml path)"


def deep_merge(base: dict, override: dict) -> dict:
    """``base`` with ``override`` merged in, recursively for nested mappings; neither is modified."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
