"""Packaging a training run as a shipped model (the two files :mod:`egoflow.pretrained` reads)."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from egoflow import pretrained
from egoflow.checkpoints import load_checkpoint


def ship(run_dir: Path, name: str, config_name: str, trained_on: str, evaluated_on: str,
         folder: Path | None = None) -> pretrained.ShippedModel:
    """Package ``run_dir`` (an ``egoflow fit`` folder with ``test/metrics.json``) as shipped model ``name``:
    the last checkpoint's weights and resolved config only (no optimiser state), and its card."""
    folder = Path(folder) if folder is not None else pretrained._folder()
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
    return pretrained.ShippedModel(name, target, card)
