"""`egoflow check-learning`: can this configuration learn? Train on a few pairs, score them against zero motion."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from egoflow.cli.choices import Mode, Precision, Variant, value
from egoflow.cli.common import check_config_options, check_precision_option, check_trainer_flags, console, fail, \
    output_folder, preset
from egoflow.cli.outputs import Output, check_outputs, shown
from egoflow.metric_labels import METRIC_LABELS


def main(
    data: Path = typer.Option(..., "--data", exists=True, dir_okay=False, help="Pair file (schema-v1 HDF5) whose "
                              "first pairs are trained on and scored."),
    batches: int = typer.Option(2, "--batches", min=1, help="Batches to overfit (Lightning's overfit_batches)."),
    config: Optional[str] = typer.Option(None, "--config", callback=preset("experiments"),
                                         help="Experiment config to check (its model, mode, K, rate, batch and "
                                              "points, unless given below)."),
    model: Optional[str] = typer.Option(None, callback=preset("model"),
                                        help="Model preset or YAML path (default: the config's, else tiny)."),
    mode: Optional[Mode] = typer.Option(None, help="Supervision (default: the config's, else full)."),
    variant: Optional[Variant] = typer.Option(None, help="total or decomposed (default: the model's)."),
    iters: Optional[int] = typer.Option(None, min=1, help="Refinement iterations K, training and scoring "
                                                          "(default: the config's, else 2)."),
    steps: Optional[int] = typer.Option(None, min=1, help="Optimiser steps (default: 300)."),
    batch_size: Optional[int] = typer.Option(None, min=1, help="Pairs per batch (default: the config's, else 4)."),
    points: Optional[int] = typer.Option(None, min=1, help="Points per cloud, training and scoring (default: the "
                                                           "config's, else 512)."),
    lr: Optional[float] = typer.Option(None, min=1e-12, help="Adam learning rate (default: the config's, else "
                                                             "1e-3)."),
    seed: Optional[int] = typer.Option(None, help="Seed of everything (default: the config's, else 0)."),
    threshold: float = typer.Option(0.5, min=1e-6, max=1.0,
                                    help="Pass when the trained ROE and RLE (EPE3D for total flow) are at most "
                                         "this share of zero motion's."),
    precision: Optional[Precision] = typer.Option(None, help="Numeric precision of the training and the scoring "
                                                  "(default: the config's, 32-true)."),
    accelerator: str = typer.Option("cpu", help="cpu, gpu, auto."),
    out: Path = typer.Option(Path("runs/check-learning"), "--out", callback=output_folder,
                             help="Run folder of the check's training."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an earlier run in --out."),
) -> None:
    from egoflow.training.learning_check import DEFAULT_STEPS, check_run_config, run_learning_check
    from egoflow.training.run import TrainerOptions
    from egoflow.training.run_folder import RUN_ENTRIES

    check_outputs([Output("--out", out, folder=True, entries=RUN_ENTRIES)],
                  [data, *(name for name in (config, model) if name is not None and Path(name).is_file())])
    check_trainer_flags(accelerator, "auto")
    from egoflow.precision import accelerator_device_type

    check_precision_option(value(precision), accelerator_device_type(accelerator))
    steps = steps or DEFAULT_STEPS
    train = {"mode": value(mode), "batch_size": batch_size, "lr": lr, "seed": seed, "precision": value(precision)}
    check_config_options({"train": {**train, "max_steps": steps}, "data": {"num_points": points},
                          "model": {"variant": value(variant), "iters_train": iters}},
                         {"num_points": "--points", "iters_train": "--iters", "max_steps": "--steps"})
    cfg = check_run_config(config, steps=steps, train=train, data={"num_points": points}, model=model,
                           model_overrides={"variant": value(variant), "iters_train": iters, "iters_eval": iters})
    console.print(f"[bold]egoflow check-learning[/] {batches} batch(es) of {cfg['train']['batch_size']} from "
                  f"{escape(shown(data))}, mode={cfg['train']['mode']} model={cfg['model']['name']} "
                  f"K={cfg['model']['iters_train']}, {steps} steps -> {escape(shown(out))}", soft_wrap=True, highlight=False)
    result = run_learning_check(cfg, data, out, batches, TrainerOptions(accelerator=accelerator, devices=1),
                                threshold=threshold, overwrite=overwrite)
    table = Table(title=f"learning check on the {result.pairs} training pairs")
    for column in ("metric", "zero motion", "trained", "trained / zero", "checked"):
        table.add_column(column, justify="left" if column == "metric" else "right")
    for key in ("EPE3D", "ROE", "RLE"):
        if key in result.trained:
            table.add_row(escape(METRIC_LABELS[key]), f"{result.zero[key]:.4f}", f"{result.trained[key]:.4f}",
                          f"{result.ratio(key):.2f}", f"<= {threshold:g}" if key in result.checked else "")
    console.print(table)
    console.print(f"training curve: {escape(shown(out / 'logs' / 'metrics.csv'))}", soft_wrap=True, highlight=False)
    if not result.passed:
        fail(f"learning check failed: {', '.join(result.missed)} not at most {threshold:g} of zero motion after "
             f"{steps} steps")
    console.print("[green]learning check passed[/]")
