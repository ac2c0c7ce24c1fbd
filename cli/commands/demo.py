"""`egoflow demo`: the whole pipeline on fresh synthetic data, as the real commands a user would type.

FlyingThings3D-like pairs of a seed no shipped model saw -> `prep check` -> a short `fit --mode hybrid`
of the shipped model's own configuration, fine-tuning the shipped weights on the new scenes (`--init`;
from scratch when no model ships: minutes of CPU training from scratch do not beat zero flow) -> `test`
of the shipped model, of that short run, of ICP and of zero flow on the same held-out pairs at the same
protocol.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from egoflow.cli.choices import InferencePrecision
from egoflow.cli.common import check_precision_option, console, fail, output_folder
from egoflow.cli.outputs import Output, check_outputs
from egoflow.data.config import MAX_TRAIN_POINTS
from egoflow.base.schema import MAX_SEED

def _run(ctx: typer.Context, args: list[str]) -> None:
    """Run one egoflow command in-process, echoing it first; a failed step stops the demo with its status."""
    console.print(f"\n[bold cyan]$ egoflow {shlex.join(args)}[/]")
    # the application this command runs in, taken from its context: egoflow.cli.app imports this module
    command = ctx.find_root().command
    # without standalone mode click returns a failed command's exit status instead of raising it
    status = command.main(args=args, prog_name="egoflow", standalone_mode=False)
    if status:
        raise typer.Exit(status)


DEFAULT_MODEL = "ft-hybrid-tiny"  # the shipped model the demo compares with, when it ships
DATA_SEED = 2027                 # scenes of another seed than any shipped model's training data (11)
FINE_TUNE_LR = 1e-4              # the paper's rate, near the end of the shipped run's decayed schedule
ROWS = {
    "shipped": "the model shipped in the package (pretrained:{name}), trained on other scenes",
    "egoflow": "this demo's own {minutes:g}-minute run of the same configuration, {start}",
    "icp": "point-to-point ICP (small_gicp): a rigid motion for the whole cloud",
    "zero": "no motion at all: the floor every method must beat",
}


def main(
    ctx: typer.Context,
    out: Path = typer.Option(Path("runs/demo"), "--out", callback=output_folder, help="Folder for the data, the run and the reports."),
    minutes: float = typer.Option(1.5, min=0.05, help="Training time budget of the demo's own run."),
    pairs: int = typer.Option(40, min=12, help="FlyingThings3D-like pairs to render (20 % held out)."),
    points: int = typer.Option(512, min=64, max=MAX_TRAIN_POINTS, help="Points per cloud in training and testing."),
    seed: int = typer.Option(0, min=0, max=MAX_SEED - DATA_SEED, help="Added to the scene seed, and the seed of "
                              "training."),
    model: str = typer.Option(DEFAULT_MODEL, help="Shipped model to evaluate (see `egoflow pretrained`)."),
    precision: InferencePrecision = typer.Option(InferencePrecision.single,
                                                 help="Numeric precision of the fine-tuning and the tests: "
                                                      "32-true or bf16-mixed (the demo runs on the CPU)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Start afresh in an existing --out."),
) -> None:
    from egoflow.pretrained import catalogue

    check_precision_option(precision.value, "cpu")  # the demo trains and tests on the CPU

    data, run, reports = out / "data", out / "run", out / "test"
    check_outputs([Output("--out", out, folder=True)])
    if out.exists() and any(out.iterdir()) and not overwrite:
        fail(f"{out}: exists and is not empty; pass --overwrite or choose another --out")
    shipped = catalogue.get(model) if model in catalogue.names() else None
    config = shipped.card["config_name"] if shipped else "ft-hybrid-k5-conv"
    flag = ["--overwrite"] if overwrite else []
    _run(ctx, ["prep", "synthetic", str(data), "--scenes", "flyingthings", "--pairs", str(pairs),
          "--seed", str(DATA_SEED + seed), *flag])
    _run(ctx, ["prep", "check", str(data / "val.h5")])
    init = ["--init", f"pretrained:{model}", "--lr", str(FINE_TUNE_LR)] if shipped else []
    _run(ctx, ["fit", "--config", config, "--data", str(data / "train.h5"), "--points", str(points),
          "--max-steps", "-1", "--max-minutes", str(minutes), "--seed", str(seed), "--accelerator", "cpu",
          "--devices", "1", "--precision", precision.value, *init, "--out", str(run), *flag])
    test = ["--data", str(data / "val.h5"), "--points", str(points), "--precision", precision.value]
    rows = ["egoflow", "icp", "zero"]
    if shipped:
        _run(ctx, ["test", f"pretrained:{model}", *test, "--out", str(reports / "shipped")])
        rows.insert(0, "shipped")
    else:
        console.print(f"[yellow]no shipped model {model!r} in this installation: its row is left out[/]")
    _run(ctx, ["test", str(run / "checkpoints" / "last.ckpt"), *test, "--out", str(reports / "egoflow")])
    _run(ctx, ["test", "--baseline", "icp", *test, "--out", str(reports / "icp")])
    _run(ctx, ["test", "--baseline", "zero", *test, "--out", str(reports / "zero")])

    from egoflow.metric_labels import METRIC_LABELS

    table = Table(title=f"egoflow demo: {points} points per cloud, held-out pairs of {data / 'val.h5'}")
    table.add_column("row")
    for label in METRIC_LABELS.values():
        table.add_column(escape(label), justify="right")  # "[m]" is not rich markup
    for row in rows:
        means = json.loads((reports / row / "metrics.json").read_text())["metrics"]
        table.add_row(row, *[f"{means[m]:.4f}" if m in means else "-" for m in METRIC_LABELS])
    console.print(table)
    for row in rows:
        start = (f"fine-tuning the shipped model on this data's training pairs at lr {FINE_TUNE_LR:g}" if shipped
                 else "from scratch")
        console.print(f"  [bold]{row}[/]: " + ROWS[row].format(name=model, minutes=minutes, start=start))
    console.print(f"pictures: {reports}/*/epe3d_histogram.png and render_*.png; run folder: {run}")
