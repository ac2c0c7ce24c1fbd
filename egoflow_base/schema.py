"""Strict typed configuration models: what a preset or a user's YAML (egoflow_base.presets) is validated as.

Every typed section derives from :class:`StrictModel`: an unknown or misspelt key is an error that names
its full path and the closest valid key, no float may be infinite or NaN, and every validation problem becomes a one-line
:class:`ConfigError` naming the path of the value.
"""

from __future__ import annotations

import difflib
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from egoflow_base.errors import ConfigError


class StrictModel(BaseModel):
    """A configuration section: unknown keys are errors that suggest the closest valid key."""

    # allow_inf_nan: pydantic's floats take .inf and .nan, which no configuration value means
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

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
