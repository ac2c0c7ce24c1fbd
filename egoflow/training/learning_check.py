"""The learning check: train on a handful of pairs, then score those same pairs against zero motion.

Lightning's ``overfit_batches`` convention: the first N batches of the training file, unshuffled, with
no augmentation and no pose dropout, so the network sees one fixed problem. A network whose gradients
arrive and do not diverge drives its errors on those pairs well below the zero-motion values; one with
a broken or exploding gradient path does not. It proves the optimisation works, nothing about
generalisation.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from egoflow.data_prep.io.files import write_atomic
from egoflow.precision import INFERENCE_PRECISIONS
from egoflow.training.config import resolve_run_config, run_settings, validate_run_config
from egoflow.evaluation.harness import evaluate
from egoflow.evaluation.loading import eval_dataset, load_network
from egoflow.evaluation.predictors import baseline_predictor, network_predictor
from egoflow.training.run import TrainerOptions, fit

# The rigid errors must fall below this share of zero motion's (EPE3D too for a total-flow model).
DEFAULT_THRESHOLD = 0.5
DEFAULT_STEPS = 300
# The check's own settings where neither an experiment config nor an option gives one: a model small enough
# to overfit a few pairs in minutes on a CPU core.
CHECK_DEFAULTS = {"train": {"mode": "full", "batch_size": 4, "lr": 1e-3, "seed": 0},
                  "data": {"num_points": 512},
                  "model": {"preset": "tiny", "iters_train": 2, "iters_eval": 2}}


def check_run_config(config_file: Optional[str | Path] = None, *, steps: int = DEFAULT_STEPS,
                     train: Optional[dict] = None, data: Optional[dict] = None, model: Optional[str] = None,
                     model_overrides: Optional[dict] = None) -> dict:
    """The configuration a check trains: :data:`CHECK_DEFAULTS`, then ``config_file``, then the options given
    (None = unset), for ``steps`` optimiser steps. So ``--config X`` checks X's model, pooling and rate."""
    options = {**(train or {}), "max_steps": steps, "epochs": 1_000_000, "log_every_steps": 1}
    return resolve_run_config(config_file, base=CHECK_DEFAULTS, train=options, data=data, model=model,
                              model_overrides=model_overrides)


@dataclass
class LearningCheckResult:
    pairs: int
    zero: dict[str, float]          # zero motion's mean metrics on the training pairs
    trained: dict[str, float]       # the trained network's
    checked: tuple[str, ...]        # the metrics the verdict is on
    threshold: float
    checkpoint: Path

    def ratio(self, metric: str) -> float:
        return self.trained[metric] / self.zero[metric] if self.zero[metric] > 0 else float("inf")

    @property
    def missed(self) -> tuple[str, ...]:
        """The checked metrics above the threshold."""
        return tuple(m for m in self.checked if self.ratio(m) > self.threshold)

    @property
    def passed(self) -> bool:
        return not self.missed


def learning_check_config(config: dict) -> dict:
    """``config`` made into one fixed problem: no augmentation, no pose dropout, every pair, no workers, and a
    constant learning rate (an epoch here is ``batches`` steps, so an epoch-based decay would end it early)."""
    cfg = copy.deepcopy(config)
    cfg["data"].update(augment=None, stride=1, num_workers=0, eval_num_points=cfg["data"]["num_points"])
    cfg["train"]["lr_decay"] = {"start_epoch": 0, "every_epochs": 1, "factor": 1.0}  # x1: constant
    if cfg["model"].get("pose") is not None:
        cfg["model"]["pose"]["dropout"] = 0.0
    return validate_run_config(cfg, "learning check")


def run_learning_check(config: dict, data: Path, out_dir: Path, batches: int, trainer: TrainerOptions,
                       threshold: float = DEFAULT_THRESHOLD, overwrite: bool = False) -> LearningCheckResult:
    """Train ``config`` (see :func:`learning_check_config`) on the first ``batches`` batches of ``data``
    into the run folder ``out_dir`` (a run there is replaced only with ``overwrite``, as in ``fit``)."""
    cfg = learning_check_config(config)
    options = TrainerOptions(accelerator=trainer.accelerator, devices=trainer.devices, strategy=trainer.strategy,
                             num_nodes=trainer.num_nodes, extra={**trainer.extra, "overfit_batches": batches})
    checkpoint = fit(cfg, [data], [], out_dir, options, overwrite=overwrite, resumable=False)
    loaded = load_network(checkpoint)
    run = run_settings(cfg)
    pairs = batches * run.train.batch_size
    dataset = eval_dataset([data], run.data.num_points, run.data.max_depth, seed=run.data.eval_seed, limit=pairs)
    # scored as trained: under the run's autocast, if any (a 64-true run's checkpoint loads as float32)
    scoring = run.train.precision if run.train.precision in INFERENCE_PRECISIONS else "32-true"
    trained = evaluate("trained", network_predictor(loaded, None, scoring), dataset, progress=False).means
    zero = evaluate("zero motion", baseline_predictor("zero"), dataset, progress=False).means
    rigid = tuple(m for m in ("ROE", "RLE") if m in trained and loaded.decomposed)
    result = LearningCheckResult(pairs=len(dataset), zero=zero, trained=trained, checked=rigid or ("EPE3D",),
                                 threshold=threshold, checkpoint=checkpoint)
    summary = {"pairs": result.pairs, "steps": run.train.max_steps, "threshold": threshold,
               "checked": list(result.checked), "passed": result.passed, "zero_motion": zero, "trained": trained,
               "ratio": {m: result.ratio(m) for m in ("EPE3D", "ROE", "RLE") if m in trained}}
    write_atomic(out_dir / "learning_check.json", json.dumps(summary, indent=2).encode())
    return result
