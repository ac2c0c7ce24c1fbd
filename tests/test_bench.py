"""The benchmarks' measuring tools (the benchmarks themselves are run by `egoflow bench`, not by tests)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from egoflow.bench.memory import PeakMemory
from egoflow.bench.report import BenchRow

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
