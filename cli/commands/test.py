"""`egoflow test`: evaluate a checkpoint (or a baseline) with the paper's metrics."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer
from rich.table import Table

from cli.common import console, fail
from egoflow.metric_labels import METRIC_LABELS


def main(
    ctx: typer.Context,
    checkpoint: Optional[Path] = typer.Argument(None, help="Checkpoint of `egoflow fit` (omit with --baseline)."),
    data: List[Path] = typer.Option(..., "--data", help="Test pair file(s) (schema-v1 HDF5)."),
    iters: Optional[List[str]] = typer.Option(
        None, "--iters", help="Inference iterations K; several give the iterations table: --iters 1 5 10 20 30 "
                              "(or 1,5,10,20,30, or --iters 1 --iters 5)."),
    baseline: Optional[str] = typer.Option(None, help="Evaluate a baseline instead: icp | zero."),
    points: Optional[int] = typer.Option(None, help="Points per cloud (default: all, the published protocol)."),
    device: str = typer.Option("cpu", help="Torch device."),
    limit: Optional[int] = typer.Option(None, help="Only the first N pairs."),
    out: Path = typer.Option(Path("runs/test"), "--out", help="Folder for metrics.json, per_pair.csv, pictures."),
    save_predictions: bool = typer.Option(False, "--save-predictions",
                                          help="Also write predictions.h5 (predicted flow and pose per pair)."),
) -> None:
    # `--iters 1 5 10`: an option takes one value, so the further numbers arrive as positional
    # arguments (the first of them possibly as CHECKPOINT); sort the numbers back into --iters.
    positional = [str(checkpoint)] * (checkpoint is not None) + list(ctx.args)
    numbers = [a for a in positional if iters and a.replace(",", "").isdigit()]
    others = [a for a in positional if a not in numbers]
    if len(others) > 1:
        fail(f"unexpected argument(s): {' '.join(others[1:])}")
    checkpoint = Path(others[0]) if others else None
    iters = [*(iters or []), *numbers]
    from data_prep.errors import DataFormatError
    from egoflow.data.dataset import UnlabelledDataError
    from egoflow.training.run import CheckpointError
    from egoflow.training.testing import TestOptions, run_tests

    if (checkpoint is None) == (baseline is None):
        fail("give either a CHECKPOINT or --baseline icp|zero")
    if baseline is not None and baseline not in ("icp", "zero"):
        fail(f"unknown baseline {baseline!r}: choose icp or zero")
    for path in [*data, *([checkpoint] if checkpoint else [])]:
        if not path.is_file():
            fail(f"{path}: no such file")
    try:
        ks = [int(k) for item in iters for k in item.split(",") if k.strip()]
    except ValueError:
        fail(f"--iters {' '.join(iters)}: expected integers, e.g. --iters 1 5 10")
    if any(k < 1 for k in ks):
        fail("--iters: K must be at least 1")
    opts = TestOptions(data=data, out=out, points=points, device=device, limit=limit,
                       save_predictions=save_predictions)
    try:
        results = run_tests(opts, checkpoint, iters=ks or [None], baseline=baseline)
    except (DataFormatError, CheckpointError, UnlabelledDataError) as exc:
        fail(str(exc))
    table = Table(title=f"egoflow test ({len(results[0].per_pair)} pairs)")
    table.add_column("run")
    present = [(k, label) for k, label in METRIC_LABELS.items() if any(k in r.means for r in results)]
    for _, label in present:
        table.add_column(label, justify="right")
    table.add_column("s / pair", justify="right")
    for r in results:
        table.add_row(r.name, *[f"{r.means[k]:.4f}" if k in r.means else "-" for k, _ in present],
                      f"{r.seconds_per_pair:.3f}")
    console.print(table)
    without_camera = sum("EPE2D" not in row for row in results[0].per_pair)
    if without_camera:
        console.print(f"note: {without_camera} of {len(results[0].per_pair)} pairs store no camera projection "
                      "(`proj`, e.g. a KITTI import without --calib): EPE2D and Acc2D "
                      + ("are left out." if without_camera == len(results[0].per_pair) else
                         "average over the other pairs."))
    console.print(f"written: {out}/metrics.json, per_pair.csv, epe3d_histogram.png, render_*.png")
