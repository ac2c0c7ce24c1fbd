"""`egoflow prep synthetic OUT`: render synthetic scenes with exact ground truth.

By default writes schema-v1 HDF5 pairs (OUT/train.h5, OUT/val.h5); with ``--raw`` a tree in
the FlyingThings3D-subset or KITTI Scene Flow 2015 file formats, for the converters.
``--scenes`` picks the scene kind (data_prep.synthetic.scenes): street or flyingthings.
"""

from __future__ import annotations

import math
import shutil
import time
from enum import Enum
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from cli.common import command_line, console, err_console, fail
from data_prep.errors import DataFormatError
from data_prep.store import open_pair_file

DEFAULT_PAIRS = 256
FT3D_FIXTURE_PAIRS = 11  # into_future pairs of the §D2 fixture scenes (train 9 + val 2)
FT3D_PAIRS_PER_SCENE = 9  # an extra scene has frames 6-15
TREE_ENTRIES = {"flyingthings": {"subset", "camera_data", "all_unused_files.txt"},
                "kitti": {"data_scene_flow", "data_scene_flow_calib", "devkit"}}


class RawFormat(str, Enum):
    flyingthings = "flyingthings"
    kitti = "kitti"


class Scenes(str, Enum):
    street = "street"
    flyingthings = "flyingthings"


class Size(str, Enum):
    small = "small"
    full = "full"


def main(
    out: Path = typer.Argument(..., help="Output directory."),
    pairs: Optional[int] = typer.Option(None, min=1, help=f"HDF5: pairs in all (default {DEFAULT_PAIRS}). "
                                        "--raw flyingthings: at least this many into_future pairs (extra scenes "
                                        "beyond the fixture's 11). --raw kitti: scenes (default 3)."),
    seed: int = typer.Option(0, help="Random seed; the same seed gives the same data."),
    scenes: Scenes = typer.Option(Scenes.street, help="street: ground, walls, a few moving boxes, gentle ego-motion; "
                                  "flyingthings: 10-25 flying boxes, spheres and cylinders in a room, camera "
                                  "motion drawn like FlyingThings3D's (HDF5 pairs and --raw flyingthings)."),
    raw: Optional[RawFormat] = typer.Option(None, help="Write a raw-format tree instead of HDF5 pairs."),
    size: Size = typer.Option(Size.small, help="small: 96x54 FlyingThings3D tree, HDF5 pairs 160x90 (street) or "
                                                 "320x180 (flyingthings), 320x96 KITTI crop; full: 960x540 "
                                                 "(KITTI 1242x375)."),
    points: Optional[int] = typer.Option(None, min=1, help="HDF5: points sampled per pair (default 4096 street, "
                                         "16384 flyingthings)."),
    val_fraction: float = typer.Option(0.2, min=0.0, max=0.99, help="HDF5: share of pairs in val.h5."),
    overwrite: bool = typer.Option(False, help="Replace existing output instead of resuming / refusing."),
) -> None:
    """Render synthetic scenes: HDF5 pairs by default, or a raw FlyingThings3D / KITTI tree."""
    started = time.perf_counter()
    if raw is RawFormat.kitti and scenes is not Scenes.street:
        fail(f"--scenes {scenes.value} has no KITTI tree: --raw kitti renders road scenes only")
    if raw is None:
        _pairs(out, pairs or DEFAULT_PAIRS, seed, scenes.value, size.value, points, val_fraction, overwrite)
    else:
        _tree(out, raw.value, pairs, seed, scenes.value, size.value, overwrite)
    console.print(f"[green]done[/] in {time.perf_counter() - started:.1f} s: {out}", highlight=False)


def _progress() -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    console=err_console, transient=True)


def _pairs(out: Path, pairs: int, seed: int, scenes: str, size: str, points: int | None, val_fraction: float,
           overwrite: bool) -> None:
    from data_prep.synthetic.pairs import split_sizes, write_synthetic_pairs

    if out.exists() and not out.is_dir():
        fail(f"{out}: exists and is not a directory")
    sizes = split_sizes(pairs, val_fraction)
    progress = _progress()
    tasks = {}
    with progress:
        for split in ("train", "val"):
            tasks[split] = progress.add_task(f"rendering {split}.h5", total=sizes[split])

        def update(split: str, done: int, total: int) -> None:
            progress.update(tasks[split], completed=done)

        try:
            paths = write_synthetic_pairs(out, pairs=pairs, seed=seed, scenes=scenes, val_fraction=val_fraction,
                                          points=points, size=size, overwrite=overwrite, created_by=command_line(),
                                          progress=update)
        except DataFormatError as exc:
            progress.stop()
            fail(str(exc))
    table = Table(title=f"synthetic {scenes} pairs in {out}, seed {seed}")
    for column in ("file", "pairs", "points min / median / max", "static share", "MB"):
        table.add_column(column, justify="left" if column == "file" else "right")
    for path in paths:
        with open_pair_file(path) as f:
            groups = [f["pairs"][pair_id] for pair_id in f["pairs"]]
            counts = np.array([g["pc1"].shape[0] for g in groups])
            static = sum(int(np.count_nonzero(g["static"][()])) for g in groups)
        shown = f"{counts.min()} / {int(np.median(counts))} / {counts.max()}" if counts.size else "—"
        share = f"{static / counts.sum():.2f}" if counts.size else "—"
        table.add_row(path.name, str(counts.size), shown, share, f"{path.stat().st_size / 1e6:.1f}")
    console.print(table)


def _tree(out: Path, raw: str, pairs: int | None, seed: int, scenes: str, size: str, overwrite: bool) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            fail(f"{out}: exists and is not empty; pass --overwrite to replace it")
        strangers = sorted({p.name for p in out.iterdir()} - TREE_ENTRIES[raw]) if out.is_dir() else [out.name]
        if strangers:
            fail(f"{out}: holds {', '.join(strangers[:3])}, which a synthetic {raw} tree does not; "
                 "refusing to replace it, choose another OUT")
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)  # an interrupted earlier render: trees are deterministic, start over
    progress = _progress()
    try:
        with progress:
            task = progress.add_task(f"rendering {raw} tree", total=None)

            def update(done: int, total: int) -> None:
                progress.update(task, completed=done, total=total)

            summary = (_flyingthings(partial, pairs, seed, scenes, size, update) if raw == "flyingthings"
                       else _kitti(partial, pairs, seed, size, update))
    except DataFormatError as exc:
        shutil.rmtree(partial, ignore_errors=True)
        fail(str(exc))
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    partial.rename(out)
    console.print(summary)


def _flyingthings(root: Path, pairs: int | None, seed: int, scenes: str, size: str, update) -> Table:
    from data_prep.synthetic.flyingthings_tree import render_flyingthings_tree

    extra = max(0, math.ceil(((pairs or 0) - FT3D_FIXTURE_PAIRS) / FT3D_PAIRS_PER_SCENE))
    extra_val = extra // 5
    truth = render_flyingthings_tree(root, seed=seed, size=size, extra_train_scenes=extra - extra_val,
                                     extra_val_scenes=extra_val, scenes=scenes, progress=update)
    intr = truth.intrinsics
    table = Table(title=f"FlyingThings3D-format tree ({scenes} scenes), seed {seed}, {intr.width}x{intr.height}, f = {intr.focal:g}")
    kinds = ("frames", "into_future", "exact_pose", "paper_pose", "paper_wrong_pose", "missing_pose")
    table.add_column("split")
    for kind in kinds:
        table.add_column(kind, justify="right")
    for split in ("train", "val"):
        counts = truth.counts(split)
        table.add_row(split, *(str(counts[kind]) for kind in kinds))
    table.caption = (f"{len(truth.scenes)} scenes; NaN pixels in train 0000000's .flo; "
                     f"{sum(int((f.depth > 35).sum()) for f in truth.frames.values())} pixels beyond 35 m")
    return table


def _kitti(root: Path, pairs: int | None, seed: int, size: str, update) -> Table:
    from data_prep.synthetic.kitti_tree import render_kitti_tree

    truth = render_kitti_tree(root, seed=seed, num_scenes=pairs or 3, size=size, progress=update)
    intr = truth.intrinsics
    table = Table(title=f"KITTI-format tree, seed {seed}, {intr.width}x{intr.height}, f = {intr.focal:g}")
    for column in ("scene", "kept", "rotation °", "|t| m", "car pixels"):
        table.add_column(column, justify="right")
    for scene in truth.scenes:
        angle = np.degrees(np.arccos(np.clip((np.trace(scene.pose_hpl[:3, :3]) - 1) / 2, -1, 1)))
        table.add_row(scene.name, "yes" if scene.kept else "no", f"{angle:.3f}",
                      f"{np.linalg.norm(scene.pose_hpl[:3, 3]):.3f}", str(int((scene.object_id == 1).sum())))
    table.caption = f"{len(truth.kept_indices)} of {len(truth.scenes)} scenes kept by train_mapping.txt"
    return table
