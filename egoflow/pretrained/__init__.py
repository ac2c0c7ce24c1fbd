"""Models shipped inside the package: ``pretrained:NAME`` wherever a checkpoint is asked for.

Each model is two files in this folder: ``NAME.ckpt`` (weights and the resolved run config, as
``egoflow fit`` writes them, without optimiser state) and ``NAME.json`` (what it was trained on, how,
and its measured metrics). Loading needs no network: the files travel with the package.
:func:`egoflow.pretrained.shipping.ship` makes the two files from a run.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from egoflow_base.errors import EgoflowError

PREFIX = "pretrained:"


class PretrainedError(EgoflowError, ValueError):
    """An unknown shipped model name; the message lists the known ones."""


@dataclass(frozen=True)
class ShippedModel:
    name: str
    checkpoint: Path
    card: dict  # the NAME.json: trained_on, training, metrics, ...


def _folder() -> Path:
    return Path(str(resources.files("egoflow.pretrained")))


def names() -> list[str]:
    """Names of the shipped models (those with both a .ckpt and a .json)."""
    folder = _folder()
    return sorted(p.stem for p in folder.glob("*.ckpt") if p.with_suffix(".json").is_file())


def get(name: str) -> ShippedModel:
    if name not in names():
        raise PretrainedError(f"{PREFIX}{name}: no such shipped model (known: {', '.join(names()) or 'none'}; "
                              "see `egoflow pretrained`)")
    ckpt = _folder() / f"{name}.ckpt"
    return ShippedModel(name, ckpt, json.loads(ckpt.with_suffix(".json").read_text()))


def resolve(checkpoint: str | Path) -> Path:
    """``pretrained:NAME`` -> the shipped file; any other value is a path, returned as it is.

    Called by :func:`egoflow.checkpoint_io.load_checkpoint` alone, so a name is resolved where it is read."""
    text = str(checkpoint)
    if text.startswith(PREFIX):
        return get(text[len(PREFIX):]).checkpoint
    return Path(checkpoint)
