"""The benchmarks of `egoflow bench` by name, and running them: each one's rows beside the machine-speed
marker measured in the same run. Importing this module is light; a benchmark's module (and torch) is
imported when it runs."""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass

# name -> module under egoflow.bench exposing run(device, repeats, quick) -> list[BenchRow]
BENCHMARKS = {
    "lattice": "egoflow.bench.lattice",
    "bcl": "egoflow.bench.bcl",
    "models": "egoflow.bench.models",
    "train": "egoflow.bench.train",
    "store": "egoflow.bench.store",
    "data": "egoflow.bench.data",
    "prep_flyingthings": "egoflow.bench.prep_flyingthings",
    "prep_kitti": "egoflow.bench.prep_kitti",
    "prep_hplflownet": "egoflow.bench.prep_hplflownet",
}
ALIASES = {"model": "models"}  # the singular as the networks issue spells it


def resolve(name: str) -> list[str]:
    """The benchmarks ``name`` stands for: ``all``, one name, or an alias."""
    return list(BENCHMARKS) if name == "all" else [ALIASES.get(name, name)]


@dataclass
class BenchResult:
    name: str
    machine: object  # egoflow.bench.machine.MachineSpeed of this run
    rows: list       # egoflow.bench.rows.BenchRow

    def to_json(self) -> dict:
        from egoflow.bench.machine import REFERENCE_MARKER

        return {"machine": asdict(self.machine) | {"reference_marker": REFERENCE_MARKER},
                "rows": [asdict(r) | {"ratio": r.ratio} for r in self.rows]}


def run_benchmarks(names: Sequence[str], *, device: str = "cpu", repeats: int = 10,
                   quick: bool = False) -> Iterator[BenchResult]:
    """Run each benchmark in turn, yielding its rows as soon as they are measured."""
    from egoflow.bench import machine

    for name in names:
        module = importlib.import_module(BENCHMARKS[name])
        marker = machine.measure(device, quick)  # the machine's speed in this run, beside every figure
        yield BenchResult(name, marker, module.run(device=device, repeats=repeats, quick=quick))
