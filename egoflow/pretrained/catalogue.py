"""The shipped models by name: ``pretrained:NAME`` resolved to the files in this folder."""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from egoflow.base.errors import EgoflowError

PREFIX = "pretrained:"


class PretrainedError(EgoflowError, ValueError):
    """An unknown shipped model name; the message lists the known ones."""


@dataclass(frozen=True)
class ShippedModel:
    name: str
    checkpoint: Path
    card: dict  # the NAME.json: trained_on, training, metrics, ...


def folder() -> Path:
    """The folder that holds the shipped models (the package's own)."""
    return Path(str(resources.files("egoflow.pretrained")))


def names() -> list[str]:
    """Names of the shipped models (those with both a .ckpt and a .json)."""
    here = folder()
    return sorted(p.stem for p in here.glob("*.ckpt") if p.with_suffix(".json").is_file())


def get(name: str) -> ShippedModel:
    if name not in names():
        raise PretrainedError(f"{PREFIX}{name}: no such shipped model (known: {', '.join(names()) or 'none'}; "
                              "see `egoflow pretrained`)")
    ckpt = folder() / f"{name}.ckpt"
    return ShippedModel(name, ckpt, json.loads(ckpt.with_suffix(".json").read_text()))


def resolve(checkpoint: str | Path) -> Path:
    """``pretrained:NAME`` -> the shipped file; any other value is a path, returned as it is.

    Called by :func:`egoflow.checkpoint_io.load_checkpoint` alone, so a name is resolved where it is read."""
    text = str(checkpoint)
    if text.startswith(PREFIX):
        return get(text[len(PREFIX):]).checkpoint
    return Path(checkpoint)
