"""The one configuration loader: YAML presets and files, validated by strict typed models.

Presets live in the repository's top-level ``configs/<kind>/<name>.yaml``; a wheel installs that folder as
``egoflow/configs`` (package data, read through ``importlib.resources``), so no top-level ``configs``
package is installed. A value with a ``/`` or a ``.yaml`` / ``.yml`` suffix is a path, anything else a
preset name.

Every typed section derives from :class:`StrictModel`: an unknown or misspelt key is an error that names
its full path and the closest valid key, and every validation problem becomes a one-line
:class:`ConfigError` naming the path of the value.
"""

from __future__ import annotations

import difflib
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from base.errors import EgoflowError


class ConfigError(EgoflowError, ValueError):
    """A preset that does not exist or a configuration that cannot be used; the message names it.

    Also a ValueError, so callers that validate other input alongside (lattice scale tables) catch both."""


def configs_root() -> Traversable:
    """The preset folder: ``egoflow/configs`` in an installed wheel, the repository's ``configs/`` otherwise.

    An editable install or a plain checkout has no ``egoflow/configs`` (the wheel's copy is made from the
    repository folder at build time), so it reads the folder beside the package.
    """
    packaged = resources.files("egoflow").joinpath("configs")
    if packaged.is_dir():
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


# --- strict typed models ----------------------------------------------------------------------------

class StrictModel(BaseModel):
    """A configuration section: unknown keys are errors that suggest the closest valid key."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            fields = list(cls.model_fields)
            for key in data:
                if key not in cls.model_fields:
                    raise PydanticCustomError("unknown_key", "unknown key",
                                              {"key": str(key), "close": closest_key(str(key), fields),
                                               "valid": ", ".join(fields)})
        return data


def _initials(name: str) -> str:
    return "".join(word[0] for word in name.split("_") if word)


def closest_key(key: str, valid: list[str]) -> str:
    """The valid key ``key`` most likely misspells ("" if none): difflib's closest, else an abbreviation
    match either way (``learning_rate`` -> ``lr``, ``bs`` -> ``batch_size``)."""
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
    if close:
        return close[0]
    abbreviated = [v for v in valid if "_" in key + v and (_initials(key) == v or _initials(v) == key)]
    return abbreviated[0] if abbreviated else ""


def problem(at: str, message: str) -> PydanticCustomError:
    """An error for a model validator to raise about its field ``at`` (a relative path like ``scales[2].up``)."""
    return PydanticCustomError("config_problem", message, {"at": at})


M = TypeVar("M", bound=BaseModel)


def _path(root: str, loc: tuple) -> str:
    out = root
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out = f"{out}.{part}" if out else str(part)
    return out


def _describe(error: dict, root: str) -> str:
    if error["type"] == "unknown_key":
        ctx = error["ctx"]
        parent = _path(root, error["loc"])
        here = f"{parent}.{ctx['key']}" if parent else ctx["key"]
        if ctx["close"]:
            return f"{here}: unknown key (did you mean {parent + '.' if parent else ''}{ctx['close']}?)"
        return f"{here}: unknown key (valid: {ctx['valid']})"
    if error["type"] == "config_problem":
        return f"{_path(_path(root, error['loc']), (error['ctx']['at'],))}: {error['msg']}"
    loc = error["loc"]
    message = error["msg"].removeprefix("Value error, ")
    shown = repr(error.get("input"))
    got = "" if error["type"] == "missing" or len(shown) > 60 else f" (got {shown})"
    return f"{_path(root, loc) or '(top level)'}: {message}{got}"


def validate(model: type[M], raw: Any, where: str, root: str = "") -> M:
    """``raw`` validated as ``model``; problems raise one ConfigError line ``where: root.path: problem; ...``."""
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        lines = list(dict.fromkeys(_describe(e, root) for e in exc.errors()))
        raise ConfigError(f"{where}: " + "; ".join(lines)) from None
