"""`egoflow demo`: the whole pipeline on built-in synthetic data, as the real commands a user would type.

raw FlyingThings3D-format tree -> `prep flyingthings` -> `fit --mode hybrid` (tiny model, a few minutes on
the CPU) -> `test` beside the ICP and zero-flow baselines.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import typer
from rich.table import Table

from cli.common import console, fail



def _run(args: list[str]) -> None:
    """Run one egoflow command in-process, echoing it first; a failed step stops the demo with its status."""
    from cli.app import app

    console.print(f"\n[bold cyan]$ egoflow {shlex.join(args)}[/]")
    command = typer.main.get_command(app)
    # without standalone mode click returns a failed command's exit status instead of raising it
    status = command.main(args=args, prog_name="egoflow", standalone_mode=False)
    if status:
        raise typer.Exit(status)


def main(
    out: Path = typer.Option(Path("runs/demo"), "--out", help="Folder for the data, the run and the reports."),
    minutes: float = typer.Option(3.0, min=0.1, help="Training time budget on this machine."),
    pairs: int = typer.Option(60, min=12, help="Synthetic into_future pairs to render."),
    points: int = typer.Option(1024, min=64, help="Points per cloud in training and testing."),
    seed: int = typer.Option(0, help="Seed of the scenes and of training."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Start afresh in an existing --out."),
) -> None:
    raw, data, run, reports = out / "raw", out / "data", out / "run", out / "test"
    if out.exists() and any(out.iterdir()) and not overwrite:
        fail(f"{out}: exists and is not empty; pass --overwrite or choose another --out")
    flag = ["--overwrite"] if overwrite else []
    _run(["prep", "synthetic", str(raw), "--raw", "flyingthings", "--pairs", str(pairs), "--seed", str(seed), *flag])
    _run(["prep", "flyingthings", str(raw / "subset"), "--camera-data", str(raw / "camera_data"),
          "--unused-files", str(raw / "all_unused_files.txt"), "--out", str(data),
          "--preset", "flyingthings3d_small", "--workers", "0", *flag])
    _run(["prep", "check", str(data / "train.h5")])
    _run(["fit", "--data", str(data / "train.h5"), "--val", str(data / "val.h5"), "--mode", "hybrid",
          "--model", "tiny", "--points", str(points), "--batch-size", "4", "--stride", "1", "--workers", "0",
          "--epochs", "1000", "--max-minutes", str(minutes), "--seed", str(seed), "--accelerator", "cpu",
          "--devices", "1", "--out", str(run)])
    best = sorted((run / "checkpoints").glob("best-*.ckpt")) or [run / "checkpoints" / "last.ckpt"]
    test = ["--data", str(data / "val.h5"), "--points", str(points)]
    _run(["test", str(best[-1]), *test, "--out", str(reports / "egoflow")])
    _run(["test", "--baseline", "icp", *test, "--out", str(reports / "icp")])
    _run(["test", "--baseline", "zero", *test, "--out", str(reports / "zero")])

    from egoflow.metric_labels import METRIC_LABELS

    table = Table(title=f"egoflow demo: validation pairs of {data / 'val.h5'}")
    table.add_column("method")
    for label in METRIC_LABELS.values():
        table.add_column(label, justify="right")
    for method in ("egoflow", "icp", "zero"):
        means = json.loads((reports / method / "metrics.json").read_text())["metrics"]
        table.add_row(method, *[f"{means[m]:.4f}" if m in means else "-" for m in METRIC_LABELS])
    console.print(table)
    console.print(f"pictures: {reports}/*/epe3d_histogram.png and render_*.png; run folder: {run}")
