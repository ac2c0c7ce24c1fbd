"""Models shipped inside the package: ``pretrained:NAME`` wherever a checkpoint is asked for.

Each model is two files in this folder: ``NAME.ckpt`` (weights and the resolved run config, as
``egoflow fit`` writes them, without optimiser state) and ``NAME.json`` (what it was trained on, how,
and its measured metrics). Loading needs no network: the files travel with the package.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from base.errors import EgoflowError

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
    """``pretrained:NAME`` -> the shipped file; any other value is a path, returned as it is."""
    text = str(checkpoint)
    if text.startswith(PREFIX):
        return get(text[len(PREFIX):]).checkpoint
    return Path(checkpoint)


def ship(run_dir: Path, name: str, config_name: str, trained_on: str, evaluated_on: str,
         folder: Path | None = None) -> ShippedModel:
    """Package ``run_dir`` (an ``egoflow fit`` folder with ``test/metrics.json``) as shipped model ``name``:
    the last checkpoint's weights and resolved config only (no optimiser state), and its card."""
    import torch

    from egoflow.checkpoints import load_checkpoint

    folder = Path(folder) if folder is not None else _folder()
    ckpt = load_checkpoint(run_dir / "checkpoints" / "last.ckpt")
    metrics = json.loads((run_dir / "test" / "metrics.json").read_text())
    config = ckpt["hyper_parameters"]["config"]
    slim = {"state_dict": ckpt["state_dict"], "hyper_parameters": {"config": config},
            "global_step": ckpt.get("global_step")}
    target = folder / f"{name}.ckpt"
    torch.save(slim, target)
    card = {"name": name, "config_name": config_name,
            "model": f"{config['model']['name']} {config['model']['variant']}, K={config['model']['iters_eval']}",
            "mode": config["train"]["mode"], "trained_on": trained_on, "evaluated_on": evaluated_on,
            "training": {"steps": ckpt.get("global_step"), "lr": config["train"]["lr"],
                         "batch_size": config["train"]["batch_size"], "points": config["data"]["num_points"],
                         "seed": config["train"]["seed"], "refine": config["train"]["refine"]},
            "protocol": {k: metrics.get(k) for k in ("points", "seed", "iters", "sampling")},
            "metrics": metrics["metrics"], "size_bytes": target.stat().st_size}
    target.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    return ShippedModel(name, target, card)
