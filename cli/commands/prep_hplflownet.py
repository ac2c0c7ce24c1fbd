"""`egoflow prep hplflownet`: HPLFlowNet's preprocessed FlyingThings3D / KITTI folders -> HDF5 pairs."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from enum import Enum

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from egoflow.cli.common import command_line, compression_name, console, err_console, fail, note
from egoflow.cli.outputs import PAIR_FILES, Output, check_outputs
from egoflow.data_prep.store.output_set import OutputInterrupted
from egoflow.data_prep.hplflownet.convert import HplOptions, SplitReport, convert_hplflownet
from egoflow.data_prep.hplflownet.layout import DATASETS

Dataset = Enum("Dataset", [(name, name) for name in DATASETS], type=str)


def main(
    root: Path = typer.Argument(..., exists=True, file_okay=False, help="FlyingThings3D_subset_processed_35m (train/, val/) or "
                                          "KITTI_processed_occ_final (<6-digit scene>/)."),
    dataset: Dataset = typer.Option(..., "--dataset", help="Which processed folder ROOT is."),
    out: Path = typer.Option(..., "--out", file_okay=False, help="Output folder: train.h5 + val.h5, or training.h5 (KITTI)."),
    calib: Optional[Path] = typer.Option(None, exists=True, file_okay=False, help="KITTI: the calib_cam_to_cam folder; gives each scene proj = "
                                                    "P_rect_02 (without it EPE2D / Acc2D are not computed)."),
    all_scenes: bool = typer.Option(False, "--all-scenes", help="KITTI: keep all 200 scenes, not only the 142 "
                                                                "with KITTI raw data."),
    keep_ground: bool = typer.Option(False, "--keep-ground", help="KITTI: keep ground points (y < -1.4 m in both "
                                                                  "clouds) and store a `ground` mask."),
    workers: int = typer.Option(1, min=0, help="Threads reading pairs ahead of the writer (0: none)."),
    limit: Optional[int] = typer.Option(None, min=1, help="Only the first N pairs of each split."),
    skip_bad: bool = typer.Option(False, "--skip-bad", help="Skip and list pairs with bad files instead of stopping."),
    compression: str = typer.Option("none", callback=compression_name, help="HDF5 codec: none (the fastest), lzf, gzip1..9, optionally "
                                                 "+shuffle."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Discard existing output and start afresh."),
) -> None:
    """Copy each pair folder (pc1.npy, pc2.npy[, Rt_rel.npy]) into a schema-v1 pair named by the folder,
    in the HPL frame."""
    dataset = dataset.value
    if dataset != "kitti" and (calib is not None or all_scenes or keep_ground):
        fail("--calib, --all-scenes and --keep-ground apply to --dataset kitti only")
    check_outputs([Output("--out", out, folder=True, entries=PAIR_FILES)], [root, calib])
    options = HplOptions(root=root, dataset=dataset, out=out, calib=calib, all_scenes=all_scenes,
                         keep_ground=keep_ground, workers=workers, limit=limit, skip_bad=skip_bad,
                         overwrite=overwrite, compression=compression)
    progress = Progress(TextColumn("[bold]prep hplflownet[/] {task.fields[split]}"), BarColumn(),
                        MofNCompleteColumn(), TimeElapsedColumn(), console=err_console, transient=True)
    tasks: dict[str, int] = {}

    def start(report: SplitReport, todo: int) -> None:
        tasks[report.split] = progress.add_task("", total=todo, split=report.split)
        progress.start()  # only now: the inputs have been checked and nothing was refused

    try:
        try:
            reports = convert_hplflownet(options, created_by=command_line(), on_start=start, notice=note,
                                         on_pair=lambda r: progress.advance(tasks[r.split]))
        finally:
            progress.stop()  # before any message: a live display would overdraw it
    except OutputInterrupted as exc:
        fail(f"interrupted; {exc.outcome}", code=130)
    except KeyboardInterrupt:  # while ROOT was being listed
        fail("interrupted before any file was written", code=130)
    for report in reports:
        print_report(report)


def print_report(report: SplitReport) -> None:
    def say(text: str) -> None:  # whole lines: they name files
        console.print(text, soft_wrap=True, highlight=False)

    if report.found == 0:
        say(f"{report.split}: no pair folders found (0 of the full set's {report.full}); nothing written")
        return
    say(f"[bold]{escape(str(report.path))}[/]: {report.written} pairs written"
        + (f", {report.resumed} already there from an earlier run" if report.resumed else "")
        + f" — {report.coverage()}; {report.planned} selected ({report.selection})")
    if report.written:
        say(f"  {report.with_pose} with pose; {report.points_written} of {report.points_in_files} points kept")
    for pair_id in report.empty:
        say(f"[yellow]pair {pair_id}: skipped[/] (no point left after the depth cut and ground rule)")
    for problem in report.bad:
        say(f"[yellow]skipped (bad input):[/] {escape(problem)}")
    seconds = max(report.seconds, 1e-9)
    say(f"  read {report.bytes_read / 1e6:.1f} MB, wrote {report.bytes_written / 1e6:.1f} MB in {report.seconds:.1f} s "
        f"({report.written / seconds:.1f} pairs/s, {report.bytes_read / 1e6 / seconds:.0f} MB/s read)")
