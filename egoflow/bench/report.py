"""One row format and one table for every benchmark, so each prints ours, its baseline and the ratio."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from rich.console import Console
from rich.table import Table


@dataclass
class BenchRow:
    what: str                         # e.g. "lattice build, batch 1, 2 threads"
    ours: float                       # measured value (median)
    unit: str = "ms"
    baseline: Optional[float] = None  # baseline value in the same unit
    baseline_name: str = ""           # e.g. "reference (docs/LATTICE_NOTES.md, this machine kind)" or "naive, same run"
    higher_is_better: bool = False    # throughput rows set this
    notes: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def ratio(self) -> Optional[float]:
        """Speed-up over the baseline (> 1 means we are better)."""
        if self.baseline is None or self.ours == 0:
            return None
        return self.ours / self.baseline if self.higher_is_better else self.baseline / self.ours


def print_rows(title: str, rows: list[BenchRow], console: Optional[Console] = None) -> None:
    console = console or Console()
    table = Table(title=title)
    for col in ("what", "ours", "baseline", "ratio", "baseline is", "notes"):
        table.add_column(col, justify="right" if col in ("ours", "baseline", "ratio") else "left")
    for r in rows:
        table.add_row(
            r.what,
            f"{r.ours:.4g} {r.unit}",
            "" if r.baseline is None else f"{r.baseline:.4g} {r.unit}",
            "" if r.ratio is None else f"{r.ratio:.2f}x",
            r.baseline_name,
            r.notes,
        )
    console.print(table)
