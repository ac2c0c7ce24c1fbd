"""`egoflow fit`: train the decomposed-flow model (full / hybrid / self-supervised)."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape

from egoflow.cli.choices import Mode, Precision, Variant, value
from egoflow.cli.common import check_config_options, check_precision_option, check_trainer_flags, checkpoint_path, console, fail, note, \
    output_folder, positive, preset
from egoflow.cli.outputs import Output, check_outputs, shown

# Options whose name is not their configuration key with dashes (the others: --lr is train.lr, ...).
_OPTION_OF_KEY = {"num_points": "--points", "num_workers": "--workers", "iters_train": "--iters"}


def _devices(value: str):
    """``--devices``: a count, ``auto``, ``-1`` (every device) or device indices ``0,2``, as Lightning takes them."""
    text = value.strip()
    indices = [part.strip() for part in text.split(",") if part.strip()]
    if text.isdigit() and int(text) >= 1:
        return int(text)
    if text == "-1":
        return -1
    if text == "auto" or ("," in text and indices and all(part.isdigit() for part in indices)):
        return text  # Lightning reads "0,2" as the device indices
    raise typer.BadParameter(f"{value!r}: expected a number of devices >= 1, 'auto', -1 (all) or indices "
                             "like 0,2", param_hint="'--devices'")


def main(
    data: List[Path] = typer.Option(..., "--data", exists=True, dir_okay=False, help="Training pair file(s) (schema-v1 HDF5); repeat for several."),
    val: Optional[List[Path]] = typer.Option(None, "--val", exists=True, dir_okay=False, help="Validation pair file(s)."),
    mode: Optional[Mode] = typer.Option(None, help="Supervision (default from the config: hybrid)."),
    config: Optional[str] = typer.Option(None, "--config", callback=preset("experiments"), help="Experiment config merged over the defaults: a recipe "
                                         "(configs/recipes), a study row (studies/street_ablation/hybrid-k5, in a "
                                         "source checkout) or a YAML path."),
    model: Optional[str] = typer.Option(None, callback=preset("model"), help="Model preset (paper, w8, small, tiny) or YAML path."),
    variant: Optional[Variant] = typer.Option(None, help="total (HPLFlowNet alone) or decomposed."),
    iters: Optional[int] = typer.Option(None, help="Pose refinement iterations K during training."),
    iters_eval: Optional[int] = typer.Option(None, help="K at validation / inference (default: the model's)."),
    epochs: Optional[int] = typer.Option(None, help="Epochs to train."),
    max_steps: Optional[int] = typer.Option(None, help="Stop after this many optimiser steps instead."),
    max_minutes: Optional[float] = typer.Option(None, callback=positive, help="Stop after this much wall time (checkpoints are kept)."),
    batch_size: Optional[int] = typer.Option(None, help="Pairs per batch."),
    points: Optional[int] = typer.Option(None, help="Points drawn per cloud."),
    stride: Optional[int] = typer.Option(None, help="Use every stride-th training pair."),
    workers: Optional[int] = typer.Option(None, help="DataLoader worker processes."),
    lr: Optional[float] = typer.Option(None, help="Adam learning rate."),
    seed: Optional[int] = typer.Option(None, help="Seed of everything."),
    precision: Optional[Precision] = typer.Option(None, help="Numeric precision (default: the config's, 32-true); "
                                                  "bf16-mixed on the CPU or a bfloat16 GPU, 16-mixed on CUDA."),
    gradient_clip: Optional[float] = typer.Option(None, help="Clip the gradient norm at this value."),
    lattice_gradient: Optional[bool] = typer.Option(None, "--lattice-gradient/--no-lattice-gradient",
                                                    help="Let the moved cloud's lattice keep the graph of its "
                                                         "positions (not in the authors' code; default: no)."),
    overfit_batches: Optional[int] = typer.Option(None, min=1, help="Train on these first batches only, "
                                                  "unshuffled (Lightning's overfit_batches: a learning check)."),
    accelerator: str = typer.Option("auto", help="cpu, gpu, auto."),
    devices: str = typer.Option("auto", help="Number of devices, 'auto', -1 (all) or device indices (0,2)."),
    strategy: str = typer.Option("auto", help="auto, ddp, ddp_spawn, ..."),
    num_nodes: int = typer.Option(1, min=1, help="Nodes for multi-node DDP."),
    out: Path = typer.Option(Path("runs/fit"), "--out", callback=output_folder,
                             help="Run folder; one that holds another run needs --resume (to continue it) or "
                                  "--overwrite."),
    overwrite: bool = typer.Option(False, "--overwrite",
                                   help="Replace the run in --out (kept until this run saves its first checkpoint)."),
    resume: Optional[Path] = typer.Option(None, exists=True, dir_okay=False,
                                          help="Resume the whole trainer state from this checkpoint."),
    init: Optional[str] = typer.Option(None, callback=checkpoint_path, metavar="CHECKPOINT",
                                       help="Initialise the weights only from this checkpoint (or pretrained:NAME)."),
    trust_checkpoint: bool = typer.Option(False, "--trust-checkpoint",
                                          help="Allow arbitrary pickled objects in --resume / --init (only for "
                                               "files you trust: unpickling can run code)."),
    limit_val_batches: Optional[int] = typer.Option(None, min=0, help="Validate on at most this many batches."),
) -> None:
    from egoflow.training.config import resolve_run_config
    from egoflow.training.run import TrainerOptions, fit
    from egoflow.training.run_folder import RunInterrupted

    if resume is not None and overwrite:
        raise typer.BadParameter("--resume continues the run in --out, --overwrite replaces it: give one",
                                 param_hint="'--overwrite'")
    if resume is not None and init is not None:
        raise typer.BadParameter("--resume continues a run with its own weights, --init starts a new run from "
                                 "another's: give one", param_hint="'--init'")
    from egoflow.training.run_folder import RUN_ENTRIES

    # --resume RUN/checkpoints/last.ckpt into RUN is the one input a run replaces: it continues it
    yaml_files = [name for name in (config, model) if name is not None and Path(name).is_file()]
    check_outputs([Output("--out", out, folder=True, entries=RUN_ENTRIES)], [*data, *(val or []), init, *yaml_files])
    train_options = {"mode": value(mode), "epochs": epochs, "max_steps": max_steps, "batch_size": batch_size, "lr": lr,
                     "seed": seed, "precision": value(precision), "gradient_clip": gradient_clip}
    if lattice_gradient is not None:
        train_options["refine"] = {"lattice_gradient": lattice_gradient}
    data_options = {"num_points": points, "stride": stride, "num_workers": workers}
    model_options = {"variant": value(variant), "iters_train": iters, "iters_eval": iters_eval}
    check_config_options({"train": train_options, "data": data_options, "model": model_options}, _OPTION_OF_KEY)
    check_trainer_flags(accelerator, strategy)
    from egoflow.precision import accelerator_device_type, precision_problem

    device_type = accelerator_device_type(accelerator)
    check_precision_option(value(precision), device_type)
    cfg = resolve_run_config(config, train=train_options, data=data_options, model=model,
                             model_overrides=model_options)
    problem = precision_problem(cfg["train"]["precision"], device_type) if device_type is not None else None
    if problem is not None:  # the config's precision, not an option: that file's problem
        fail(f"{config}: train.precision: {problem}")
    extra = {} if limit_val_batches is None else {"limit_val_batches": limit_val_batches}
    if overfit_batches is not None:
        extra["overfit_batches"] = overfit_batches
    if max_minutes is not None:
        extra["max_time"] = timedelta(minutes=max_minutes)
    options = TrainerOptions(accelerator=accelerator, devices=_devices(devices), strategy=strategy,
                             num_nodes=num_nodes, extra=extra)
    console.print(f"[bold]egoflow fit[/] mode={cfg['train']['mode']} model={cfg['model']['name']} "
                  f"variant={cfg['model']['variant']} K={cfg['model']['iters_train']} -> {escape(shown(out))}",
                  soft_wrap=True, highlight=False)
    try:
        best = fit(cfg, data, val or [], out, options, resume=resume, init=init, trust_checkpoint=trust_checkpoint,
                   overwrite=overwrite, notice=note)
    except RunInterrupted as exc:
        fail(f"interrupted; {exc.outcome}", code=130)
    except KeyboardInterrupt:  # a DDP rank that does not own the folder
        fail("interrupted", code=130)
    console.print(f"best checkpoint: {shown(best)}", soft_wrap=True, highlight=False)  # a path on one line
