"""`egoflow prep flyingthings`: FlyingThings3D subset + full-dataset camera data -> HDF5 pairs with poses."""

from __future__ import annotations

import re
from contextlib import closing, contextmanager
from pathlib import Path
from typing import Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.cli.choices import Pairing, SplitChoice
from egoflow.cli.common import command_line, compression_name, console, err_console, fail, note, positive
from egoflow.cli.outputs import PAIR_FILES, Output, check_outputs
from egoflow.data_prep.store.output_set import OutputInterrupted


def _parse_shard(text: Optional[str]) -> Optional[tuple[int, int]]:
    if text is None:
        return None
    match = re.fullmatch(r"(\d+)/(\d+)", text.strip())
    if not match or not 1 <= int(match.group(1)) <= int(match.group(2)):
        raise typer.BadParameter(f"{text!r}: expected K/N with 1 <= K <= N, e.g. 1/4")
    return int(match.group(1)), int(match.group(2))


def main(
    subset_root: Path = typer.Argument(..., exists=True, file_okay=False,
                                       help="FlyingThings3D subset root holding train/ and val/."),
    camera_data: Path = typer.Option(..., "--camera-data", exists=True, file_okay=False,
                                     help="Full dataset's camera data root (TRAIN|TEST/A|B|C/NNNN/camera_data.txt)."),
    unused_files: Path = typer.Option(..., "--unused-files", exists=True, dir_okay=False,
                                      help="The full dataset's all_unused_files.txt."),
    out: Path = typer.Option(..., "--out", file_okay=False, help="Output folder: train.h5 and val.h5 (schema v1)."),
    split: SplitChoice = typer.Option(SplitChoice.all, help="Which split(s) to convert."),
    preset: str = typer.Option("flyingthings3d", help="Dataset preset in configs/datasets (camera, max_depth) or a YAML path."),
    focal: Optional[float] = typer.Option(None, callback=positive, help="Override the preset's focal length (pixels)."),
    cx: Optional[float] = typer.Option(None, help="Override the preset's principal point x."),
    cy: Optional[float] = typer.Option(None, help="Override the preset's principal point y."),
    max_depth: Optional[float] = typer.Option(None, callback=positive,
                                              help="Keep points with depth < this in both clouds (default: the "
                                                   f"preset's, else the published {MAX_DEPTH_M:g} m)."),
    compression: Optional[str] = typer.Option(None, callback=compression_name,
                                              help="HDF5 codec: none, lzf, gzip1..9, optionally +shuffle "
                                                   "(preset: none, the fastest)."),
    pose_pairing: Pairing = typer.Option(Pairing.exact, help="exact: pose of frame -> frame+1 of the same scene; "
                                         "paper: the reference's subset index i -> i+1 (wrong across scene ends)."),
    require_pose: bool = typer.Option(True, "--require-pose/--no-require-pose",
                                      help="Skip pairs without both camera poses, or write them without `pose`."),
    workers: int = typer.Option(2, min=0, help="Worker processes computing pairs (0: in the main process)."),
    limit: Optional[int] = typer.Option(None, min=1, help="Convert only the first N pairs of each split (after --shard)."),
    shard: Optional[str] = typer.Option(None, callback=_parse_shard, metavar="K/N",
                                        help="Convert the K-th of N contiguous blocks of pairs into "
                                             "OUT/<split>.shard-K-of-N.h5; a later run without --shard merges them."),
    check_poses: int = typer.Option(0, "--check-poses", min=0, help="Afterwards, check the pose convention on N random pairs."),
    skip_bad: bool = typer.Option(False, "--skip-bad", help="Skip pairs with bad input files and list them, instead of failing."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
) -> None:
    """Convert the FlyingThings3D subset into HDF5 point-cloud pairs with ground-truth relative poses."""
    from egoflow.data_prep.flyingthings.prepare import convert_flyingthings, settings_from_preset

    check_outputs([Output("--out", out, folder=True, entries=PAIR_FILES)],
                  [subset_root, camera_data, unused_files, preset if Path(preset).is_file() else None])
    settings = settings_from_preset(preset, focal=focal, cx=cx, cy=cy, max_depth=max_depth, compression=compression,
                                    pairing=pose_pairing.value, require_pose=require_pose, workers=workers,
                                    skip_bad=skip_bad, overwrite=overwrite, shard=shard)
    splits = ["train", "val"] if split is SplitChoice.all else [split.value]
    results = convert_flyingthings(subset_root, camera_data, unused_files, out, splits, settings, limit=limit,
                                   check_pairs=check_poses, created_by=command_line(), progress=_progress,
                                   notice=note)
    try:
        with closing(results):  # Ctrl-C while a report prints: the output set is closed (and restored) here
            for result in results:
                _print_report(result.report)
                if result.pose_check is not None:
                    _print_pose_check(result.pose_check, settings)
    except OutputInterrupted as exc:
        fail(f"interrupted; {exc.outcome}", code=130)
    except KeyboardInterrupt:
        fail("interrupted between two splits; " + ("the earlier files were put back" if overwrite else
                                                   "rerun the same command to continue"), code=130)


@contextmanager
def _progress(split: str):
    progress = Progress(TextColumn(f"{split:>5}"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("{task.fields[rate]}"), TextColumn("ETA"), TimeRemainingColumn(),
                        console=err_console, transient=True)
    with progress:
        task = progress.add_task(split, total=None, rate="")

        def on_start(report, pairs_to_compute: int) -> None:
            progress.update(task, total=pairs_to_compute)

        def on_pair(report) -> None:
            progress.advance(task)
            speed = progress.tasks[task].speed
            progress.update(task, rate=f"{speed:.1f} pairs/s" if speed else "")

        yield on_start, on_pair


def _print_report(report) -> None:
    import numpy as np  # late: `egoflow --help` need not load it

    table = Table(title=f"prep flyingthings: {report.split} -> {report.path}", show_header=False)
    table.add_column("what")
    table.add_column("value", justify="right")
    table.add_row("pairs in the split (into_future files)", str(report.candidates))
    table.add_row("pairs this run covers (after --shard/--limit)", str(report.planned))
    table.add_row("pairs written", str(report.written))
    if report.resumed:
        table.add_row("pairs already written (resumed)", str(report.resumed))
    if report.merged:
        table.add_row("pairs taken from shard files", str(report.merged))
    for reason in ("no pose", "empty after masks", "bad input"):
        table.add_row(f"pairs skipped: {reason}", str(report.skipped.get(reason, 0)))
    table.add_row("pairs with non-finite pixels dropped", f"{report.non_finite_pairs} ({report.pixel_counts['non_finite']} pixels)")
    if report.points:
        pts = np.asarray(report.points)
        table.add_row("points per pair, min/median/max", f"{pts.min()} / {int(np.median(pts))} / {pts.max()}")
    per_pair = report.bytes_written / report.written / 1e6 if report.written else 0.0
    table.add_row("bytes written", f"{report.bytes_written / 1e6:.1f} MB ({per_pair:.2f} MB/pair)")
    rate = f", {report.written / report.seconds:.1f} pairs/s" if report.seconds and report.written else ""
    table.add_row("time", f"{report.seconds:.1f} s{rate}")
    console.print(table)
    for line in report.bad:
        console.print(f"[yellow]skipped (bad input):[/] {line}", highlight=False, soft_wrap=True)


def _print_pose_check(result, settings) -> None:
    import numpy as np  # late: `egoflow --help` need not load it

    table = Table(title=f"pose convention check on {len(result.pairs)} pairs: share of points whose flow "
                        "the ego-motion explains within 1 cm")
    for column in ("convention", "mean", "min", "max"):
        table.add_column(column, justify="left" if column == "convention" else "right")
    for conv in result.conventions:
        f = np.asarray(conv.fractions)
        table.add_row(conv.name, f"{f.mean():.3f}", f"{f.min():.3f}", f"{f.max():.3f}")
    console.print(table)
    console.print(f"camera rigs: max |inv(L)·R − translation({settings.camera.baseline:g},0,0)| = "
                  f"{result.max_rig_offset_error:.2e}, max |RᵀR − I| = {result.max_orthonormal_error:.2e}",
                  highlight=False)
    console.print("expected: the chosen convention explains about the static share of the points, "
                  "every alternative about none", highlight=False)
    if result.cross_scene:
        chosen = result.conventions[0]
        shares = ", ".join(f"{pid} ({chosen.fractions[result.pairs.index(pid)]:.3f})" for pid in result.cross_scene)
        console.print(f"checked pairs whose pose spans two scenes (--pose-pairing paper), with the chosen "
                      f"convention's share: {shares}", highlight=False)
