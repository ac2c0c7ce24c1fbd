"""The benchmarks' measuring tools, and one smoke run of every benchmark and of the demo at a tiny size."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.bench import machine
from egoflow.bench.peak_memory import PeakMemory, in_fresh_process
from egoflow.bench.rows import BenchRow, print_rows
from egoflow.bench.timing import median_time

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /proc/self/clear_refs")


@linux_only
def test_peak_memory_sees_a_block_s_own_peak_after_a_larger_earlier_one():
    with PeakMemory() as large:
        block = np.ones(400 * 2**20 // 8)  # 400 MiB, touched
        del block
    with PeakMemory() as small:
        block = np.ones(40 * 2**20 // 8)
        del block
    assert large.exact and small.exact
    assert 390 < large.above_start_mib < 480
    assert 35 < small.above_start_mib < 120  # the earlier 400 MiB peak is not carried over


def test_ratio_follows_the_direction_of_better():
    assert BenchRow("t", 2.0, "s", baseline=6.0).ratio == pytest.approx(3.0)
    assert BenchRow("r", 30.0, "pairs/s", baseline=10.0, higher_is_better=True).ratio == pytest.approx(3.0)
    assert BenchRow("no baseline", 1.0).ratio is None


def test_machine_marker_is_positive_and_printed_with_the_rows():
    speed = machine.measure(quick=True)
    assert speed.matmul_gflops > 0 and speed.copy_gbs > 0 and speed.threads >= 1
    console = Console(width=400, record=True)
    rows = [BenchRow("ours vs same-run baseline", 2.0, "ms", baseline=5.0, baseline_name="naive, same run"),
            BenchRow("ours beside a published figure", 2.0, "ms", reference=8.0, reference_name="paper")]
    print_rows("t", rows, console, machine=speed)
    text = console.export_text()
    assert f"float32 matmul {speed.matmul_gflops:.0f} GFLOP/s" in text
    assert speed.bf16_matmul_gflops > 0 and f"bf16 matmul {speed.bf16_matmul_gflops:.0f} GFLOP/s" in text
    assert "machine marker of that day unknown" in text
    # columns: what, ours, baseline (same run), ratio, baseline is, published reference, notes
    same_run, published = ([cell.strip() for cell in line.split("│")[1:-1]]
                           for line in text.splitlines() if line.startswith("│ ours"))
    assert same_run[2:5] == ["5 ms", "2.50x", "naive, same run"]
    assert published[2:6] == ["", "", "", "8 ms (paper)"]  # a published figure is never divided


def test_timer_takes_the_median_and_counts_cpu_time():
    calls = []

    def step():
        calls.append(1)
        sum(range(20000))

    timing = median_time(step, repeats=3)
    assert len(calls) == 4  # one warm-up, three timed
    assert 0 < timing.wall_s < 1 and 0 <= timing.cpu_s < 1


def _square_and_threads(x: int) -> tuple[int, int, int]:
    import os

    import torch
    return x * x, torch.get_num_threads(), os.getpid()


def test_fresh_process_runner_returns_the_child_s_result_with_our_thread_count():
    import os

    import torch
    saved = torch.get_num_threads()
    torch.set_num_threads(1)  # not the default a new process starts with on a multi-core machine
    try:
        square, threads, pid = in_fresh_process(_square_and_threads, 7)
    finally:
        torch.set_num_threads(saved)
    assert (square, threads) == (49, 1) and pid != os.getpid()


@pytest.mark.slow
def test_bench_all_quick_and_a_tiny_demo(tmp_path):
    """Every benchmark runs and writes honest rows; the demo runs end to end at its smallest size."""
    runner = CliRunner()
    result = runner.invoke(app, ["bench", "all", "--quick", "--repeats", "1", "--json", str(tmp_path / "b.json")])
    assert result.exit_code == 0, result.output
    benches = json.loads((tmp_path / "b.json").read_text())
    assert {"lattice", "bcl", "models", "store", "data", "prep_flyingthings", "prep_kitti", "train"} <= set(benches)
    for name, bench in benches.items():
        assert bench["machine"]["matmul_gflops"] > 0 and bench["machine"]["copy_gbs"] > 0, name
        assert bench["machine"]["bf16_matmul_gflops"] > 0, name
        for row in bench["rows"]:
            assert row["ours"] == row["ours"], (name, row["what"])  # not NaN
            if row["ratio"] is not None:  # every ratio is against a baseline measured in this run
                assert "same run" in row["baseline_name"], (name, row["what"])
    assert "machine marker, this run" in result.output
    # the training step under bf16-mixed beside the float32 fast step, its memory and `egoflow test`'s
    train = {row["what"].strip(): row for row in benches["train"]["rows"]}
    for what in ("fast ops, bf16-mixed", "peak memory, first step, bf16-mixed", "egoflow test --precision bf16-mixed"):
        assert train[what]["ours"] > 0 and train[what]["baseline_name"] == "fast ops float32, same run", what
    step = next(row for what, row in train.items() if what.startswith("train step"))
    flops = step["extra"]["dense_matmul_flops"]
    # the same products; the cycle's second pass starts at points the bf16 flow moved, whose lattice may hold
    # a vertex more or less
    assert flops["fast"] > 0 and flops["reference"] > 0 and abs(flops["bf16"] - flops["fast"]) < 0.01 * flops["fast"]

    demo = runner.invoke(app, ["demo", "--out", str(tmp_path / "demo"), "--minutes", "0.1", "--pairs", "12",
                               "--points", "64"])
    assert demo.exit_code == 0, demo.output
    assert "egoflow demo:" in demo.output
    from egoflow.cli.commands.demo import DEFAULT_MODEL
    from egoflow.pretrained import catalogue

    shipped = DEFAULT_MODEL in catalogue.names()
    # the demo's own run fine-tunes the shipped model when there is one
    assert (f"--init pretrained:{DEFAULT_MODEL}" in demo.output) == shipped
    rows = ("egoflow", "icp", "zero") + (("shipped",) if shipped else ())
    for method in rows:  # every row evaluated, and said plainly what it is
        assert "EPE3D" in json.loads((tmp_path / f"demo/test/{method}/metrics.json").read_text())["metrics"]
        assert f"{method}: " in demo.output
