"""`egoflow bench NAME`: run one benchmark of egoflow.bench (or all of them)."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from egoflow.cli.common import console, output_file, torch_device
from egoflow.cli.outputs import Output, check_outputs
from egoflow.bench.registry import ALIASES, BENCHMARKS, resolve, run_benchmarks

BenchName = Enum("BenchName", [(n, n) for n in [*BENCHMARKS, *ALIASES, "all"]], type=str)


def main(
    name: BenchName = typer.Argument("all", help="Benchmark to run (model = models)."),
    device: str = typer.Option("cpu", callback=torch_device, help="Torch device, e.g. cpu or cuda."),
    repeats: int = typer.Option(10, min=1, help="Timed repetitions after warm-up (the median is reported)."),
    quick: bool = typer.Option(False, help="Smaller inputs, for a smoke run."),
    json_out: Optional[Path] = typer.Option(None, "--json", dir_okay=False, callback=output_file, help="Also write the rows to this JSON file."),
) -> None:
    from egoflow.bench.rows import print_rows

    if json_out is not None:
        check_outputs([Output("--json", json_out)])
    results = {}
    for result in run_benchmarks(resolve(name.value), device=device, repeats=repeats, quick=quick):
        print_rows(f"egoflow bench {result.name} ({device})", result.rows, console, machine=result.machine)
        results[result.name] = result.to_json()
    if json_out is not None:
        from egoflow.data_prep.io.files import write_atomic

        write_atomic(json_out, json.dumps(results, indent=2).encode())
