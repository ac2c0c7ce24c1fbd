"""`egoflow prep kitti`: KITTI Scene Flow 2015 training scenes -> OUT/training.h5 (docs/DATA_SPEC.md §C)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from egoflow.cli.common import command_line, compression_name, console, err_console, fail, note, positive
from egoflow.cli.outputs import PAIR_FILES, Output, check_outputs
from egoflow.data_prep.store.output_set import OutputInterrupted
from egoflow.data_prep.kitti.backproject import MAX_DEPTH_M, PUBLISHED_BASELINE_M
from egoflow.data_prep.kitti.convert import DEFAULT_COMPRESSION, MIN_INLIER_FRACTION, GroundRule, KittiOptions, convert_kitti
from egoflow.data_prep.kitti.ground import PUBLISHED_GROUND_Y
from egoflow.data_prep.kitti.summary import KittiReport


def main(
    kitti_root: Path = typer.Argument(..., exists=True, file_okay=False, help="The data_scene_flow folder (training/disp_occ_0, disp_occ_1, "
                                                "flow_occ, obj_map)."),
    out: Path = typer.Option(..., "--out", file_okay=False, help="Output folder; the pairs go to OUT/training.h5."),
    calib: Optional[Path] = typer.Option(None, exists=True, file_okay=False, help="calib_cam_to_cam folder (or the data_scene_flow_calib "
                                                    "folder); default: beside KITTI_ROOT."),
    mapping: Optional[Path] = typer.Option(None, exists=True, dir_okay=False, help="devkit mapping/train_mapping.txt: keep scene i iff line i "
                                                      "is non-empty (default: the shipped list of 142 scenes)."),
    all_scenes: bool = typer.Option(False, "--all-scenes", help="Convert every scene found, not only the 142 "
                                                                "with KITTI raw data."),
    ground_y: Optional[float] = typer.Option(None, help=f"Ground = y below this (m, HPL y up) in both clouds "
                                                        f"(default {PUBLISHED_GROUND_Y}: the published rule)."),
    ground_plane: Optional[float] = typer.Option(None, callback=positive, help="Instead fit the road plane per scene and call ground "
                                                            "every point less than this many metres above it."),
    keep_ground: bool = typer.Option(False, "--keep-ground", help="Keep ground points and store a `ground` mask."),
    max_depth: float = typer.Option(MAX_DEPTH_M, callback=positive, help="Keep points with depth below this in both clouds (m)."),
    baseline: float = typer.Option(PUBLISHED_BASELINE_M, callback=positive, help="Stereo baseline for Z = f·B/d (m); the "
                                                                       "published protocol's 0.54 (true ≈ 0.5327)."),
    workers: int = typer.Option(1, min=1, help="Processes reading and back-projecting scenes."),
    compression: str = typer.Option(DEFAULT_COMPRESSION, callback=compression_name, help="HDF5 codec: none (the fastest), lzf, gzip1..9, "
                                                              "optionally +shuffle (gzip4+shuffle: 2.5x smaller)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Back-project each scene into index-aligned HPL clouds, estimate its ego-motion on the static
    background, remove the ground, and write one pair per scene."""
    if ground_y is not None and ground_plane is not None:
        fail("--ground-y and --ground-plane are alternatives; give one of them")
    check_outputs([Output("--out", out, folder=True, entries=PAIR_FILES)], [kitti_root, calib, mapping])
    rule = GroundRule(plane_height=ground_plane,
                      y_threshold=PUBLISHED_GROUND_Y if ground_y is None else ground_y, keep=keep_ground)
    options = KittiOptions(root=kitti_root, out=out, calib=calib, mapping=mapping, all_scenes=all_scenes,
                           ground=rule, max_depth=max_depth, baseline=baseline, workers=workers,
                           overwrite=overwrite, compression=compression)
    progress = Progress(TextColumn("[bold]prep kitti[/]"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), TextColumn("{task.description}"), console=err_console,
                        transient=True)
    task = progress.add_task("", total=None)

    def start(report: KittiReport, todo: int) -> None:
        progress.update(task, total=todo)
        progress.start()  # only now: the inputs have been checked and nothing was refused

    try:
        try:
            report = convert_kitti(
                options, created_by=command_line(), on_start=start, notice=note,
                on_scene=lambda r: progress.update(task, advance=1, description=r.scenes[-1].scene),
            )
        finally:
            _stop(progress)  # before any message: a live display would overdraw it
    except OutputInterrupted as exc:
        fail(f"interrupted; {exc.outcome}", code=130)
    except KeyboardInterrupt:  # while the scenes were being listed
        fail("interrupted before any file was written", code=130)
    print_report(report)


def _stop(progress: Progress) -> None:
    if progress.live.is_started:
        progress.stop()


def _stats(values: np.ndarray, fmt: str) -> list[str]:
    if values.size == 0:
        return ["-", "-", "-"]
    return [format(float(v), fmt) for v in (values.min(), np.median(values), values.max())]


def print_report(report: KittiReport) -> None:
    """Scenes written, points per scene before/after ground removal, pose statistics, time."""
    selection = report.selection
    console.print(f"[bold]{report.path}[/]: {len(report.written)} scenes written"
                  + (f", {report.resumed} already there from an earlier run" if report.resumed else "")
                  + f" — {selection.describe()}; ground: {report.ground_rule}")
    table = Table(title="per scene (written in this run)")
    for column in ("quantity", "min", "median", "max"):
        table.add_column(column, justify="left" if column == "quantity" else "right")
    table.add_row("points before ground removal", *_stats(report.column("points_before_ground"), ".0f"))
    table.add_row("points stored", *_stats(report.column("points_after_ground"), ".0f"))
    table.add_row("pose rotation (deg)", *_stats(report.column("rotation_deg", with_pose=True), ".3f"))
    table.add_row("pose translation (m)", *_stats(report.column("translation_m", with_pose=True), ".3f"))
    table.add_row("pose inlier fraction", *_stats(report.column("inlier_fraction", with_pose=True), ".3f"))
    table.add_row("pose RMS residual (m)", *_stats(report.column("rms_m", with_pose=True), ".4f"))
    console.print(table)
    for scene in report.without_pose:
        console.print(f"[yellow]scene {scene.scene}: written without pose[/] ({scene.pose_problem}; "
                      f"a fit needs inlier fraction ≥ {MIN_INLIER_FRACTION})")
    for scene in report.skipped:
        console.print(f"[yellow]scene {scene.scene}: skipped[/] ({scene.skipped})")
    for scene in report.scenes:
        if scene.note:
            console.print(f"scene {scene.scene}: {scene.note}")
    rate = len(report.scenes) / report.seconds if report.seconds > 0 else float("nan")
    console.print(f"{len(report.written)} written, {len(report.without_pose)} without pose, "
                  f"{len(report.skipped)} skipped; {report.bytes_written / 1e6:.1f} MB in {report.seconds:.1f} s "
                  f"({rate:.1f} scenes/s)")
