"""`egoflow view`: interactive HTML pages of evaluated pairs (pc1, pc2, pc1 + predicted flow, metrics, ego-motion)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from egoflow.cli.choices import Baseline, value
from egoflow.cli.common import checkpoint_path, console, fail, output_folder, parse_points, refinement_count, \
    seed_number, torch_device
from egoflow.cli.commands.test import PUBLISHED_POINTS, PUBLISHED_SEED
from egoflow.cli.outputs import Output, check_outputs


def main(
    checkpoint: Optional[str] = typer.Argument(None, callback=checkpoint_path, metavar="[CHECKPOINT]",
                                               help="Checkpoint of `egoflow fit`, or pretrained:NAME (omit with "
                                                    "--baseline)."),
    data: Path = typer.Option(..., "--data", exists=True, dir_okay=False, help="Pair file (schema-v1 HDF5)."),
    baseline: Optional[Baseline] = typer.Option(None, help="View a baseline's flow instead of a checkpoint's."),
    pairs: int = typer.Option(2, min=1, max=1000, help="How many of the file's first pairs to view (a page each)."),
    points: str = typer.Option(str(PUBLISHED_POINTS), callback=parse_points, metavar="N|all",
                               help="Points per cloud, sampled as `egoflow test` samples them; 'all': every point."),
    seed: int = typer.Option(PUBLISHED_SEED, callback=seed_number,
                             help="Seed of the evaluation sampling (the points `egoflow test` scores)."),
    iters: Optional[int] = typer.Option(None, callback=refinement_count, help="Inference iterations K (default: the model's)."),
    device: str = typer.Option("cpu", callback=torch_device, help="Torch device."),
    out: Path = typer.Option(Path("runs/view"), "--out", callback=output_folder, help="Folder for view_<pair>.html."),
    trust_checkpoint: bool = typer.Option(False, "--trust-checkpoint",
                                          help="Allow arbitrary pickled objects in CHECKPOINT (only for files "
                                               "you trust: unpickling can run code)."),
) -> None:
    from egoflow.evaluation.pair_view import ViewOptions, write_views

    if (checkpoint is None) == (baseline is None):
        fail("give either a CHECKPOINT or --baseline " + "|".join(b.value for b in Baseline), code=2)
    check_outputs([Output("--out", out, folder=True, entries=("view_*.html",))], [checkpoint, data])
    opts = ViewOptions(data=data, out=out, pairs=pairs, points=points, seed=seed, device=device, iters=iters,
                       trust_checkpoint=trust_checkpoint)
    pages = write_views(opts, checkpoint, baseline=value(baseline))
    for page in pages:
        console.print(f"written: {page}", highlight=False)
    console.print("open a page in any browser: it needs no network", highlight=False)
