"""`egoflow prep synthetic OUT`: render synthetic scenes with exact ground truth.

By default writes schema-v1 HDF5 pairs (OUT/train.h5, OUT/val.h5); with ``--raw`` a tree in
the FlyingThings3D-subset or KITTI Scene Flow 2015 file formats, for the converters.
``--scenes`` picks the scene kind (egoflow.data_prep.synthetic.scenes): street or flyingthings.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.markup import escape
from rich.table import Table

from egoflow.cli.choices import RawFormat, Scenes, Size
from egoflow.cli.common import command_line, console, err_console, fail, note, seed_number
from egoflow.cli.outputs import Output, check_outputs, shown
from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.rigid import rotation_angle_and_translation
from egoflow.data_prep.store.output_set import OutputInterrupted
from egoflow.data_prep.synthetic.pairs import empty_splits, too_few_pairs
from egoflow.data_prep.synthetic.prepare import DEFAULT_PAIRS, prepare_pairs, prepare_tree


def main(
    out: Path = typer.Argument(..., help="Output directory."),
    pairs: Optional[int] = typer.Option(None, min=1, help=f"HDF5: pairs in all (default {DEFAULT_PAIRS}). "
                                        "--raw flyingthings: at least this many into_future pairs (extra scenes "
                                        "beyond the fixture's 11). --raw kitti: scenes (default 3)."),
    seed: int = typer.Option(0, callback=seed_number, help="Random seed; the same seed gives the same data."),
    scenes: Scenes = typer.Option(Scenes.street, help="street: ground, walls, a few moving boxes, gentle ego-motion; "
                                  "flyingthings: 10-25 flying boxes, spheres and cylinders in a room, camera "
                                  "motion drawn like FlyingThings3D's (HDF5 pairs and --raw flyingthings)."),
    raw: Optional[RawFormat] = typer.Option(None, help="Write a raw-format tree instead of HDF5 pairs."),
    size: Size = typer.Option(Size.small, help="small: 96x54 FlyingThings3D tree, HDF5 pairs 160x90 (street) or "
                                                 "320x180 (flyingthings), 320x96 KITTI crop; full: 960x540 "
                                                 "(KITTI 1242x375)."),
    points: Optional[int] = typer.Option(None, min=1, help="HDF5: points sampled per pair (default 4096 street, "
                                         "32768 flyingthings)."),
    val_fraction: float = typer.Option(0.2, min=0.0, max=0.99, help="HDF5: share of pairs in val.h5."),
    overwrite: bool = typer.Option(False, help="Replace existing output instead of resuming / refusing."),
) -> None:
    """Render synthetic scenes: HDF5 pairs by default, or a raw FlyingThings3D / KITTI tree."""
    if raw is None and empty_splits(pairs or DEFAULT_PAIRS, val_fraction):
        raise typer.BadParameter(too_few_pairs(pairs or DEFAULT_PAIRS, val_fraction), param_hint="'--pairs'")
    check_outputs([Output("OUT", out, folder=True)])
    started = time.perf_counter()
    progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                        console=err_console, transient=True)
    try:
        with progress:
            if raw is None:
                task = progress.add_task("rendering pairs", total=None)
                summaries = prepare_pairs(
                    out, pairs=pairs or DEFAULT_PAIRS, seed=seed, scenes=scenes.value, size=size.value,
                    points=points, val_fraction=val_fraction, overwrite=overwrite, created_by=command_line(), notice=note,
                    progress=lambda split, done, total: progress.update(
                        task, description=f"rendering {split}.h5", completed=done, total=total))
            else:
                task = progress.add_task(f"rendering {raw.value} tree", total=None)
                truth = prepare_tree(out, raw.value, pairs=pairs, seed=seed, scenes=scenes.value, size=size.value,
                                     overwrite=overwrite,
                                     progress=lambda done, total: progress.update(task, completed=done, total=total))
    except DataFormatError as exc:
        fail(str(exc))
    except OutputInterrupted as exc:
        fail(f"interrupted; {exc.outcome}", code=130)
    if raw is None:
        console.print(_pairs_table(summaries, f"synthetic {scenes.value} pairs in {out}, seed {seed}"))
    elif raw is RawFormat.flyingthings:
        console.print(_flyingthings_table(truth, scenes.value, seed))
    else:
        console.print(_kitti_table(truth, seed))
    console.print(f"[green]done[/] in {time.perf_counter() - started:.1f} s: {escape(shown(out))}", highlight=False,
                  soft_wrap=True)


def _pairs_table(summaries, title: str) -> Table:
    table = Table(title=title)
    for column in ("file", "pairs", "points min / median / max", "static share", "MB"):
        table.add_column(column, justify="left" if column == "file" else "right")
    for s in summaries:
        shown = " / ".join(str(n) for n in s.points) if s.points else "—"
        share = f"{s.static_share:.2f}" if s.static_share is not None else "—"
        table.add_row(s.path.name, str(s.pairs), shown, share, f"{s.megabytes:.1f}")
    return table


def _flyingthings_table(truth, scenes: str, seed: int) -> Table:
    intr = truth.intrinsics
    table = Table(title=f"FlyingThings3D-format tree ({scenes} scenes), seed {seed}, {intr.width}x{intr.height}, "
                        f"f = {intr.focal:g}")
    kinds = ("frames", "into_future", "exact_pose", "paper_pose", "paper_wrong_pose", "missing_pose")
    table.add_column("split")
    for kind in kinds:
        table.add_column(kind, justify="right")
    for split in ("train", "val"):
        counts = truth.counts(split)
        table.add_row(split, *(str(counts[kind]) for kind in kinds))
    table.caption = (f"{len(truth.scenes)} scenes; NaN pixels in train 0000000's .flo; "
                     f"{sum(int((f.depth > MAX_DEPTH_M).sum()) for f in truth.frames.values())} pixels beyond {MAX_DEPTH_M:g} m")
    return table


def _kitti_table(truth, seed: int) -> Table:
    intr = truth.intrinsics
    table = Table(title=f"KITTI-format tree, seed {seed}, {intr.width}x{intr.height}, f = {intr.focal:g}")
    for column in ("scene", "kept", "rotation °", "|t| m", "car pixels"):
        table.add_column(column, justify="right")
    for scene in truth.scenes:
        angle, length = rotation_angle_and_translation(scene.pose_hpl)
        table.add_row(scene.name, "yes" if scene.kept else "no", f"{angle:.3f}", f"{length:.3f}",
                      str(int((scene.object_id == 1).sum())))
    table.caption = f"{len(truth.kept_indices)} of {len(truth.scenes)} scenes kept by train_mapping.txt"
    return table
