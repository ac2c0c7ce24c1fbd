"""Peak memory of a block of code: the resident set on the CPU, the CUDA allocator on a GPU.

On Linux the kernel's high-water mark of the resident set (VmHWM) is reset when the block starts
(``/proc/self/clear_refs``), so each block reports its own peak even after an earlier, larger one;
``above_start`` is that peak minus what was resident when the block started: what the measured
work itself needed. Elsewhere the process's lifetime peak (``ru_maxrss``) is all there is, and
``exact`` is False.

The allocator keeps memory a process freed (glibc raises its mmap threshold after a large free),
so a second run of the same work needs little new memory: :func:`peak_in_fresh_process` measures
the first run in a fresh process, which is what a DataLoader or converter worker pays.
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


def _measure(setup: Callable[..., Callable[[], object]], args: tuple, device: str, threads: int | None) -> float:
    if threads is not None:
        torch.set_num_threads(threads)  # a spawned process starts with the default, not the parent's
    step = setup(*args)
    with PeakMemory(device) as memory:
        step()
    return memory.above_start_mib


def peak_in_fresh_process(setup: Callable[..., Callable[[], object]], *args, device: str = "cpu") -> float:
    """MiB that ``step()`` needs above its start, for ``step = setup(*args)`` (the setup is not counted).

    On the CPU this runs in a fresh (spawned) process, so ``setup`` must be a module-level function;
    on a GPU in this process (the CUDA allocator's peak is exact, and a second CUDA context is slow).
    """
    threads = torch.get_num_threads()
    if str(device).startswith("cuda"):
        return _measure(setup, args, device, None)
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(_measure, (setup, args, device, threads))
