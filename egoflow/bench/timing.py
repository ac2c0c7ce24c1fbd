"""The one timer of the benchmarks: median wall-clock and CPU time of a step after a warm-up."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Timing:
    wall_s: float  # median wall-clock seconds of one step
    cpu_s: float   # median CPU seconds of this process (all its threads) for one step: what other
                   # jobs sharing the cores inflate less than the wall time

    @property
    def wall_ms(self) -> float:
        return self.wall_s * 1e3

    @property
    def cpu_ms(self) -> float:
        return self.cpu_s * 1e3


def median_time(step: Callable[[], object], repeats: int, device: str = "cpu", *, warmup: bool = True,
                setup: Callable[[], object] | None = None) -> Timing:
    """Run ``step`` once to warm up (allocator, caches, first-call paths), then ``repeats`` timed times;
    ``setup`` runs untimed before every timed repetition (e.g. evicting the inputs from the page cache).

    On a GPU the device is synchronised around each step, so queued work is not timed into the
    next step and the step's own work is all inside its time.
    """
    cuda = str(device).startswith("cuda")
    if warmup:
        step()
    walls, cpus = [], []
    for _ in range(max(repeats, 1)):
        if cuda:
            torch.cuda.synchronize()
        if setup is not None:
            setup()
        start, start_cpu = time.perf_counter(), time.process_time()
        step()
        if cuda:
            torch.cuda.synchronize()
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - start_cpu)
    return Timing(statistics.median(walls), statistics.median(cpus))
