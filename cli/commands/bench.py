"""`egoflow bench NAME`: run one benchmark module of egoflow.bench (or all of them)."""

from __future__ import annotations

import importlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Optional

import typer

from cli.common import console, fail

# name -> module under egoflow.bench exposing run(device, repeats, quick) -> list[BenchRow]
BENCHMARKS = {
    "lattice": "egoflow.bench.lattice",
    "bcl": "egoflow.bench.bcl",
    "models": "egoflow.bench.models",
    "store": "egoflow.bench.store",
    "data": "egoflow.bench.data",
    "prep_flyingthings": "egoflow.bench.prep_flyingthings",
    "prep_kitti": "egoflow.bench.prep_kitti",
    "prep_hplflownet": "egoflow.bench.prep_hplflownet",
}
ALIASES = {"model": "models"}  # the singular as the networks issue spells it


def main(
    name: str = typer.Argument("all", help=f"Benchmark to run: {', '.join(BENCHMARKS)} or all."),
    device: str = typer.Option("cpu", help="Torch device, e.g. cpu or cuda."),
    repeats: int = typer.Option(10, min=1, help="Timed repetitions after warm-up (the median is reported)."),
    quick: bool = typer.Option(False, help="Smaller inputs, for a smoke run."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the rows to this JSON file."),
) -> None:
    names = list(BENCHMARKS) if name == "all" else [ALIASES.get(name, name)]
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        fail(f"unknown benchmark {unknown[0]!r}; choose from {', '.join(BENCHMARKS)} or all")
    from egoflow.bench import machine
    from egoflow.bench.report import print_rows

    results = {}
    for n in names:
        try:
            module = importlib.import_module(BENCHMARKS[n])
        except ModuleNotFoundError as exc:
            if exc.name != BENCHMARKS[n]:
                raise
            console.print(f"[yellow]benchmark {n!r} is not available yet[/]")
            if len(names) == 1:
                raise typer.Exit(2)
            continue
        marker = machine.measure(device, quick)  # the machine's speed in this run, beside every figure
        rows = module.run(device=device, repeats=repeats, quick=quick)
        print_rows(f"egoflow bench {n} ({device})", rows, console, machine=marker)
        results[n] = {"machine": asdict(marker) | {"reference_marker": machine.REFERENCE_MARKER},
                      "rows": [asdict(r) | {"ratio": r.ratio} for r in rows]}
    if json_out is not None:
        json_out.write_text(json.dumps(results, indent=2))
