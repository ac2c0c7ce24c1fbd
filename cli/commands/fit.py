"""`egoflow fit`: train the decomposed-flow model (full / hybrid / self-supervised)."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path
from typing import List, Optional

import typer

from cli.choices import Mode, Variant, value
from cli.common import checkpoint_path, console


def _devices(value: str):
    return int(value) if value.isdigit() else value


def main(
    data: List[Path] = typer.Option(..., "--data", exists=True, dir_okay=False, help="Training pair file(s) (schema-v1 HDF5); repeat for several."),
    val: Optional[List[Path]] = typer.Option(None, "--val", exists=True, dir_okay=False, help="Validation pair file(s)."),
    mode: Optional[Mode] = typer.Option(None, help="Supervision (default from the config: hybrid)."),
    config: Optional[str] = typer.Option(None, "--config", help="Experiment config merged over the defaults: a name "
                                         "in configs/experiments (ablation-hybrid-decomposed-k5) or a YAML path."),
    model: Optional[str] = typer.Option(None, help="Model preset (paper, w8, small, tiny) or YAML path."),
    variant: Optional[Variant] = typer.Option(None, help="total (HPLFlowNet alone) or decomposed."),
    iters: Optional[int] = typer.Option(None, help="Pose refinement iterations K during training."),
    iters_eval: Optional[int] = typer.Option(None, help="K at validation / inference (default: the model's)."),
    epochs: Optional[int] = typer.Option(None, help="Epochs to train."),
    max_steps: Optional[int] = typer.Option(None, help="Stop after this many optimiser steps instead."),
    max_minutes: Optional[float] = typer.Option(None, help="Stop after this much wall time (checkpoints are kept)."),
    batch_size: Optional[int] = typer.Option(None, help="Pairs per batch."),
    points: Optional[int] = typer.Option(None, help="Points drawn per cloud."),
    stride: Optional[int] = typer.Option(None, help="Use every stride-th training pair."),
    workers: Optional[int] = typer.Option(None, help="DataLoader worker processes."),
    lr: Optional[float] = typer.Option(None, help="Adam learning rate."),
    seed: Optional[int] = typer.Option(None, help="Seed of everything."),
    precision: Optional[str] = typer.Option(None, help="Lightning precision, e.g. 32-true, bf16-mixed."),
    gradient_clip: Optional[float] = typer.Option(None, help="Clip the gradient norm at this value."),
    lattice_gradient: Optional[bool] = typer.Option(None, "--lattice-gradient/--no-lattice-gradient",
                                                    help="Let the moved cloud's lattice keep the graph of its "
                                                         "positions (not in the authors' code; default: no)."),
    overfit_batches: Optional[int] = typer.Option(None, min=1, help="Train on these first batches only, "
                                                  "unshuffled (Lightning's overfit_batches: a learning check)."),
    accelerator: str = typer.Option("auto", help="cpu, gpu, auto."),
    devices: str = typer.Option("auto", help="Number of devices or 'auto'."),
    strategy: str = typer.Option("auto", help="auto, ddp, ddp_spawn, ..."),
    num_nodes: int = typer.Option(1, help="Nodes for multi-node DDP."),
    out: Path = typer.Option(Path("runs/fit"), "--out", help="Run folder."),
    resume: Optional[Path] = typer.Option(None, exists=True, dir_okay=False,
                                          help="Resume the whole trainer state from this checkpoint."),
    init: Optional[str] = typer.Option(None, callback=checkpoint_path, metavar="CHECKPOINT",
                                       help="Initialise the weights only from this checkpoint (or pretrained:NAME)."),
    trust_checkpoint: bool = typer.Option(False, "--trust-checkpoint",
                                          help="Allow arbitrary pickled objects in --resume / --init (only for "
                                               "files you trust: unpickling can run code)."),
    limit_val_batches: Optional[int] = typer.Option(None, help="Validate on at most this many batches."),
) -> None:
    from egoflow.training.config import resolve_run_config
    from egoflow.training.run import TrainerOptions, fit

    refine = {"refine": {"lattice_gradient": lattice_gradient}} if lattice_gradient is not None else {}
    cfg = resolve_run_config(
        config,
        train={"mode": value(mode), "epochs": epochs, "max_steps": max_steps, "batch_size": batch_size, "lr": lr,
               "seed": seed, "precision": precision, "gradient_clip": gradient_clip, **refine},
        data={"num_points": points, "stride": stride, "num_workers": workers},
        model=model, model_overrides={"variant": value(variant), "iters_train": iters, "iters_eval": iters_eval})
    extra = {} if limit_val_batches is None else {"limit_val_batches": limit_val_batches}
    if overfit_batches is not None:
        extra["overfit_batches"] = overfit_batches
    if max_minutes is not None:
        extra["max_time"] = timedelta(minutes=max_minutes)
    options = TrainerOptions(accelerator=accelerator, devices=_devices(devices), strategy=strategy,
                             num_nodes=num_nodes, extra=extra)
    console.print(f"[bold]egoflow fit[/] mode={cfg['train']['mode']} model={cfg['model']['name']} "
                  f"variant={cfg['model']['variant']} K={cfg['model']['iters_train']} -> {out}")
    best = fit(cfg, data, val or [], out, options, resume=resume, init=init, trust_checkpoint=trust_checkpoint)
    console.print(f"best checkpoint: {best}")
