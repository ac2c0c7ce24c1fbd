"""Packaging a training run as a shipped model (the two files :mod:`egoflow.pretrained` reads)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping, Optional, Sequence

from egoflow.pretrained import catalogue
from egoflow.checkpoint_io import load_checkpoint, save_checkpoint
from egoflow.models.config import load_model_config
from egoflow.base.errors import ConfigError

PROTOCOL_KEYS = ("points", "seed", "iters", "sampling")
WIDTH_KEYS = ("point_mlp", "scales", "fc", "head")  # a network part's width table


def _widths_of_its_own(model: dict) -> list[str]:
    """The parts (``flow``, ``pose``) of a resolved model config whose width table is not its preset's."""
    try:
        preset = load_model_config(model["name"]).to_dict()
    except ConfigError:  # a model of its own name: no preset to compare with
        return []
    return [part for part in ("flow", "pose") if isinstance(model.get(part), dict)
            and any(model[part].get(key) != preset[part].get(key) for key in WIDTH_KEYS)]


def _evaluation(metrics_file: Path) -> dict:
    scored = json.loads(Path(metrics_file).read_text())
    return {"protocol": {k: scored.get(k) for k in PROTOCOL_KEYS}, "metrics": scored["metrics"]}


def _timer_minutes(ckpt: dict) -> Optional[float]:
    timer = ckpt.get("callbacks", {}).get("Timer")
    seconds = timer.get("time_elapsed", {}).get("train") if isinstance(timer, dict) else None
    return None if seconds is None else seconds / 60


def _training(ckpt: dict, wall_minutes: Optional[float], config_name: Optional[str] = None) -> dict:
    config = ckpt["hyper_parameters"]["config"]
    training = {} if config_name is None else {"config_name": config_name}
    training.update(steps=ckpt.get("global_step"), lr=config["train"]["lr"], batch_size=config["train"]["batch_size"],
                    points=config["data"]["num_points"], seed=config["train"]["seed"], refine=config["train"]["refine"])
    if wall_minutes is None:
        wall_minutes = _timer_minutes(ckpt)
    if wall_minutes is not None:
        training["wall_minutes"] = round(float(wall_minutes), 1)
    return training


def stage_summary(run_dir: Path, config_name: str, wall_minutes: Optional[float] = None) -> dict:
    """An earlier stage of a shipped run, for :func:`ship`'s ``earlier_stages``: what the card's ``training``
    says of a run, read from ``run_dir``'s last checkpoint, with its config name. ``wall_minutes``: as in
    :func:`ship` (for a checkpoint that kept no timer, e.g. a shipped one)."""
    return _training(load_checkpoint(Path(run_dir) / "checkpoints" / "last.ckpt"), wall_minutes, config_name)


def ship(run_dir: Path, name: str, config_name: str, trained_on: str, evaluated_on: str,
         folder: Path | None = None, *, tests: Sequence[str] = ("test",),
         baselines: Optional[Mapping[str, Sequence[Path]]] = None,
         wall_minutes: Optional[float] = None,
         earlier_stages: Sequence[Mapping] = ()) -> catalogue.ShippedModel:
    """Package ``run_dir`` (an ``egoflow fit`` folder) as shipped model ``name``: the last checkpoint's
    weights and resolved config only (no optimiser state), and its card.

    ``tests``: subfolders of ``run_dir`` holding an ``egoflow test`` ``metrics.json`` each, one per
    protocol; the first is the card's headline ``metrics`` / ``protocol``, all of them its
    ``evaluations``. ``baselines``: e.g. ``{"icp": [metrics.json, ...]}`` scored on the same pairs, one
    file per protocol. ``wall_minutes``: the training run's wall time, for the card's budget; by default the
    training time that Lightning's timer (``fit --max-minutes``) kept in the checkpoint, across resumes.
    ``earlier_stages``: for a run started with ``fit --init``, the runs it was initialised from, first
    first, each a :func:`stage_summary`; the card then lists them and sums the budget."""
    folder = Path(folder) if folder is not None else catalogue.folder()
    ckpt = load_checkpoint(run_dir / "checkpoints" / "last.ckpt")
    evaluations = [_evaluation(run_dir / test / "metrics.json") for test in tests]
    config = ckpt["hyper_parameters"]["config"]
    slim = {"state_dict": ckpt["state_dict"], "hyper_parameters": {"config": config},
            "global_step": ckpt.get("global_step")}
    target = folder / f"{name}.ckpt"
    save_checkpoint(slim, target)
    training = _training(ckpt, wall_minutes)
    if earlier_stages:
        training["earlier_stages"] = [dict(stage) for stage in earlier_stages]
        stage_minutes = [stage.get("wall_minutes") for stage in earlier_stages] + [training.get("wall_minutes")]
        if None not in stage_minutes:
            training["total_wall_minutes"] = round(sum(stage_minutes), 1)
    model = config["model"]
    description = f"{model['name']} {model['variant']}, K={model['iters_eval']}"
    pooling = (model.get("pose") or {}).get("pooling", "mean")
    if pooling != "mean":  # an option, not the paper's network: say so on the card
        description += f", pose descriptor pooling {pooling}"
    widths = _widths_of_its_own(model)
    if widths:
        description += ", " + " and ".join(widths) + f" widths other than {model['name']}'s"
    card = {"name": name, "config_name": config_name, "model": description,
            "mode": config["train"]["mode"], "trained_on": trained_on, "evaluated_on": evaluated_on,
            "training": training, "protocol": evaluations[0]["protocol"], "metrics": evaluations[0]["metrics"],
            "evaluations": evaluations,
            "baselines": {label: [_evaluation(f) for f in files] for label, files in (baselines or {}).items()},
            "size_bytes": target.stat().st_size}
    if widths:  # the width table itself, for a reader without the config
        card["widths"] = {part: {key: model[part][key] for key in WIDTH_KEYS if key in model[part]} for part in widths}
    target.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    return catalogue.ShippedModel(name, target, card)
