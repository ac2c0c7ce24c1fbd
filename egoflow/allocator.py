"""Keep freed CPU memory in the process: glibc's malloc settings for a training or evaluation run.

PyTorch's CPU allocator asks malloc for every tensor and frees it at once. glibc serves blocks above
its mmap threshold (128 KiB at first, raised only after such a block is freed) with fresh ``mmap``s and
returns the top of its heap to the kernel above 128 KiB; each new block then faults in every page on
first touch. A lattice step allocates and drops many tables of 1-10 MB: with glibc's defaults a tiny
hybrid K = 5 training step faults in 1-30 thousand pages, with these settings mostly fewer than 10
(a few thousand when a step needs more memory than any before; docs/performance.md).
:func:`keep_freed_memory` raises the mmap threshold to 32 MiB (glibc's largest) and the trim threshold
to 1 GiB, so such blocks come from the heap and their pages are reused. Results are unchanged;
the process keeps up to 1 GiB of freed memory for its next allocations.

It is an option, off by default: fewer page faults did not make the step measurably faster on the
project's machine (``egoflow bench train`` measures it per case, docs/performance.md). With
``EGOFLOW_CPU_ALLOCATOR=keep`` the CLI applies it once per process. Only glibc (Linux) has these
settings; elsewhere nothing changes. CUDA memory has its own caching allocator.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

ENV_VARIABLE = "EGOFLOW_CPU_ALLOCATOR"
MMAP_THRESHOLD = 32 << 20   # glibc's maximum (HEAP_MAX_SIZE / 2 on 64-bit)
TRIM_THRESHOLD = 1 << 30
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt parameters, <malloc.h>


def keep_freed_memory(force: bool = False) -> bool:
    """Apply the settings above if ``EGOFLOW_CPU_ALLOCATOR=keep`` (or ``force``); True if glibc took them."""
    if not (force or os.environ.get(ENV_VARIABLE, "default").lower() == "keep"):
        return False
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    libc = ctypes.CDLL(name)
    mallopt = getattr(libc, "mallopt", None)  # glibc only (musl has no such function)
    if mallopt is None:
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
