"""Strict typed configuration models: what a preset or a user's YAML (egoflow.base.presets) is validated as.

Every typed section derives from :class:`StrictModel`: an unknown or misspelt key is an error that names
its full path and the closest valid key, no float may be infinite or NaN, and every validation problem becomes a one-line
:class:`ConfigError` naming the path of the value.
"""

from __future__ import annotations

import difflib
import types
from typing import Annotated, Any, TypeVar, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from egoflow.base.errors import ConfigError


def _takes_bool(annotation: Any) -> bool:
    """Whether a field of this type means a true/false value (``bool``, ``Optional[bool]``, ``Any``)."""
    if annotation is bool or annotation is Any:
        return True
    if get_origin(annotation) is Annotated:
        return _takes_bool(get_args(annotation)[0])
    if get_origin(annotation) in (Union, types.UnionType):
        return any(_takes_bool(arg) for arg in get_args(annotation))
    return False


# Every seed (a config's, `--seed` of every command, the API's): numpy's and Lightning's range, so a seed
# is never refused deep inside a run, nor one wrapped into another.
MAX_SEED = 2 ** 32 - 1
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]


class StrictModel(BaseModel):
    """A configuration section: unknown keys are errors that suggest the closest valid key, and a true/false
    where a number or a name is due is refused (pydantic would read ``epochs: true`` as 1 epoch)."""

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
                value = data[key]
                if isinstance(value, bool) and not _takes_bool(cls.model_fields[key].annotation):
                    raise problem(str(key), f"expected {_kind(cls.model_fields[key].annotation)}, not true/false "
                                            f"(got {value!r})")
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


def _kind(annotation: Any) -> str:
    """``a number`` or ``a value``: what a field of this type holds, in words."""
    if get_origin(annotation) in (Annotated, Union, types.UnionType):
        return _kind(next(arg for arg in get_args(annotation) if arg is not type(None)))
    return "a number" if annotation in (int, float) else "a value"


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
