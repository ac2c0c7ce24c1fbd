"""`egoflow prep check FILE.h5`: validate a pair file and summarise it; non-zero exit on any problem."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.markup import escape
from rich.table import Table

from egoflow.cli.common import console, err_console, fail
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.store.check import CheckReport, Stats, check_store, Quantiles
from egoflow.data_prep.store.schema import ROTATION_TOL


def _pair_file(value: Path) -> Path:
    """FILE: an existing regular file, refused before any work (exit 2) otherwise."""
    from egoflow.base.input_files import file_problem

    problem = file_problem(value)
    if problem:
        raise typer.BadParameter(f"{value}: {'is a folder, not an HDF5 file' if value.is_dir() else problem}")
    return value


def main(
    file: Path = typer.Argument(..., callback=_pair_file, metavar="FILE", help="HDF5 pair file (schema egoflow.pairs v1), e.g. OUT/train.h5."),
    max_problems: int = typer.Option(20, min=1, help="Problems listed in full; the rest are counted."),
) -> None:
    progress = Progress(TextColumn("checking {task.description}"), BarColumn(), MofNCompleteColumn(),
                        TimeRemainingColumn(), console=err_console, transient=True)
    with progress:
        task = progress.add_task(file.name, total=None)
        try:
            report = check_store(file, on_pair=lambda done, total: progress.update(task, completed=done,
                                                                                   total=total))
        except DataFormatError as exc:
            progress.stop()
            fail(str(exc))
    _print_summary(report)
    if not report.ok:
        for problem in report.problems[:max_problems]:
            console.print(f"[red]problem:[/] {escape(problem)}", highlight=False, soft_wrap=True)
        if len(report.problems) > max_problems:
            console.print(f"… and {len(report.problems) - max_problems} more", highlight=False)
        fail(f"{file}: {len(report.problems)} problem(s) found")
    console.print(f"[green]ok:[/] {escape(str(file))}: {report.pairs} pairs, no problems", highlight=False, soft_wrap=True)


def _stats(stats: Stats, fmt: str) -> str:
    if not stats.count:
        return "—"
    return f"{stats.min:{fmt}} / {stats.median:{fmt}} / {stats.max:{fmt}}"


def _quantiles(quantiles: Quantiles) -> str:
    return " / ".join(f"{v:.2f}" for v in quantiles.values)


def _print_summary(report: CheckReport) -> None:
    attrs = report.attrs
    table = Table(title=str(report.path), show_header=False)
    table.add_column("what")
    table.add_column("value")
    for name in ("schema", "schema_version", "dataset", "split", "frame", "created_by"):
        table.add_row(name, str(attrs.get(name, "(missing)")))
    table.add_row("pairs", str(report.pairs))
    table.add_row("points per pair, min/median/max", _stats(report.points, ".0f"))
    if report.pc2_points.count:
        table.add_row(f"pc2 points ({report.pc2_points.count} pairs)", _stats(report.pc2_points, ".0f"))
    table.add_row("pairs with a pose", f"{report.rotation_deg.count} of {report.pairs}")
    table.add_row("pose rotation °, min/median/max", _stats(report.rotation_deg, ".3f"))
    table.add_row("pose |t|, min/median/max", _stats(report.translation, ".3f"))
    for name, count in sorted(report.masks.items()):
        table.add_row(f"mask {name!r}", f"in {count} pairs")
    if report.static_share.count:
        table.add_row("static share, min/10%/median/90%/max", _quantiles(report.static_share))
    table.add_row("rotation tolerance", f"|RᵀR - I|, |det R - 1| ≤ {ROTATION_TOL:g}")
    table.add_row("problems", f"[red]{len(report.problems)}[/]" if report.problems else "[green]0[/]")
    console.print(table)
