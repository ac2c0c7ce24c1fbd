"""Peak memory of a block of code: the resident set on the CPU, the CUDA allocator on a GPU.

On Linux the kernel's high-water mark of the resident set (VmHWM) is reset when the block starts
(``/proc/self/clear_refs``), so each block reports its own peak even after an earlier, larger one;
``above_start`` is that peak minus what was resident when the block started: what the measured
work itself needed. Elsewhere the process's lifetime peak (``ru_maxrss``) is all there is, and
``exact`` is False.

The allocator keeps memory a process freed (glibc raises its mmap threshold after a large free),
so a second run of the same work needs little new memory: :func:`peak_in_fresh_process` measures
the first run in a fresh process (:func:`in_fresh_process`, the benchmarks' one runner), which is
what a DataLoader or converter worker pays.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
import resource
from collections.abc import Callable
from pathlib import Path

import torch

_STATUS = Path("/proc/self/status")
_CLEAR_REFS = Path("/proc/self/clear_refs")
MIB = 2**20


def _status_bytes(field: str) -> int | None:
    try:
        for line in _STATUS.read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024  # kB
    except OSError:
        return None
    return None


def _reset_high_water_mark() -> bool:
    try:
        _CLEAR_REFS.write_text("5")  # "5": reset the peak resident set size (Linux >= 4.0)
    except OSError:
        return False
    return True


class PeakMemory:
    """``with PeakMemory(device) as peak: work()`` then ``peak.peak_bytes``, ``peak.above_start``."""

    def __init__(self, device: str = "cpu"):
        self.cuda = str(device).startswith("cuda")
        self.peak_bytes = 0
        self.above_start = 0
        self.exact = True

    def __enter__(self) -> PeakMemory:
        gc.collect()
        if self.cuda:
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
            self._start = torch.cuda.memory_allocated()
        else:
            self.exact = _reset_high_water_mark() and _status_bytes("VmRSS") is not None
            self._start = _status_bytes("VmRSS") if self.exact else 0
        return self

    def __exit__(self, *exc) -> None:
        if self.cuda:
            torch.cuda.synchronize()
            self.peak_bytes = torch.cuda.max_memory_allocated()
        elif self.exact:
            self.peak_bytes = _status_bytes("VmHWM") or 0
        else:
            self.peak_bytes = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # kB on Linux
        self.above_start = max(0, self.peak_bytes - self._start)

    @property
    def above_start_mib(self) -> float:
        return self.above_start / MIB


def _with_threads(threads: int, fn: Callable, args: tuple):
    torch.set_num_threads(threads)  # a new process starts with torch's default, not the parent's
    return fn(*args)


def _fresh_context():
    """Fresh processes fork from a server that has only imported torch: as fresh as a spawned
    process (nothing has run or been freed in it) without paying torch's import (5-20 s on a busy
    2-core machine) for every measurement. Spawn where the platform has no fork server."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    context = mp.get_context("forkserver")
    context.set_forkserver_preload(["torch"])
    return context


def in_fresh_process(fn: Callable, *args, device: str = "cpu"):
    """``fn(*args)`` in a fresh process with this process's torch thread count: the one runner of
    the benchmarks. ``fn`` must be a module-level function, its arguments and result picklable.
    On a GPU it runs in this process (the CUDA allocator's peak is per process already, and a
    second CUDA context is slow)."""
    if str(device).startswith("cuda"):
        return fn(*args)
    with _fresh_context().Pool(1) as pool:
        return pool.apply(_with_threads, (torch.get_num_threads(), fn, args))


def _peak_above_start(setup: Callable[..., Callable[[], object]], args: tuple, device: str) -> float:
    step = setup(*args)
    with PeakMemory(device) as memory:
        step()
    return memory.above_start_mib


def peak_in_fresh_process(setup: Callable[..., Callable[[], object]], *args, device: str = "cpu") -> float:
    """MiB that ``step()`` needs above its start, for ``step = setup(*args)`` (the setup is not
    counted), measured on the first run in a fresh process (:func:`in_fresh_process`)."""
    return in_fresh_process(_peak_above_start, setup, args, device, device=device)
