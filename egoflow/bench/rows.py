"""One row format and one table for every benchmark.

A row's ratio is against a ``baseline`` measured in the same run, never against a constant. A
published ``reference`` figure (the reference implementation, measured on another day) is printed
beside ours without a ratio; the table's caption gives the machine-speed marker of this run
(:mod:`egoflow.bench.machine`) and that of the reference's day, so the two can be set side by side.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from rich.console import Console
from rich.table import Table

from egoflow.bench.machine import REFERENCE_MARKER, MachineSpeed


@dataclass
class BenchRow:
    what: str                         # e.g. "lattice build, batch 1, 2 threads"
    ours: float                       # measured value (median)
    unit: str = "ms"
    baseline: Optional[float] = None  # baseline measured in the same run, same unit
    baseline_name: str = ""           # e.g. "reference-style computation, same run"
    higher_is_better: bool = False    # throughput rows set this
    notes: str = ""
    extra: dict = field(default_factory=dict)
    reference: Optional[float] = None  # published figure of the reference implementation, same unit
    reference_name: str = ""           # where it was published and on what machine kind

    @property
    def ratio(self) -> Optional[float]:
        """Speed-up over the same-run baseline (> 1 means we are better)."""
        if self.baseline is None or self.ours == 0:
            return None
        return self.ours / self.baseline if self.higher_is_better else self.baseline / self.ours


def print_rows(title: str, rows: list[BenchRow], console: Optional[Console] = None,
               machine: Optional[MachineSpeed] = None) -> None:
    console = console or Console()
    table = Table(title=title, caption=None if machine is None else caption(machine, rows))
    for col in ("what", "ours", "baseline, same run", "ratio", "baseline is", "published reference", "notes"):
        table.add_column(col, justify="right" if col in ("ours", "baseline, same run", "ratio") else "left")
    for r in rows:
        table.add_row(
            r.what,
            f"{r.ours:.4g} {r.unit}",
            "" if r.baseline is None else f"{r.baseline:.4g} {r.unit}",
            "" if r.ratio is None else f"{r.ratio:.2f}x",
            r.baseline_name,
            "" if r.reference is None else f"{r.reference:.4g} {r.unit} ({r.reference_name})",
            r.notes,
        )
    console.print(table)


def caption(machine: MachineSpeed, rows: list[BenchRow]) -> str:
    text = machine.describe()
    if any(r.reference is not None for r in rows):
        text += (f". Published reference figures: another day, machine marker of that day {REFERENCE_MARKER}; "
                 "set beside ours, not divided")
    return text
