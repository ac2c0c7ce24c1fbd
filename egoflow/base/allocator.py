"""Keep freed CPU memory in the process: glibc's malloc thresholds, for code that allocates and drops
many arrays of a few MB (a lattice step's tables, the FlyingThings converter's per-pair arrays).

glibc serves blocks above its mmap threshold (128 KiB at first, raised after such a block is freed,
up to 32 MiB on 64-bit) with fresh ``mmap``s, and returns the top of its heap to the kernel once more
than its trim threshold (128 KiB) is free there; each new block then faults in every page on first
touch. :func:`keep_freed_memory` fixes the mmap threshold at 32 MiB and raises the trim threshold,
so such blocks come from the heap and their pages are reused. Results are unchanged; the process
keeps up to the trim threshold of freed memory for its next allocations. Only glibc (Linux) has
these settings; elsewhere nothing changes. CUDA memory has its own caching allocator.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

# Every block of the callers is far below it. glibc before 2.35 refuses (mallopt returns 0) more
# than HEAP_MAX_SIZE / 2, which is 32 MiB on 64-bit; later versions take any value.
MMAP_THRESHOLD = 32 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt parameters, <malloc.h>


def keep_freed_memory(trim_threshold: int) -> bool:
    """Serve blocks below :data:`MMAP_THRESHOLD` from the heap and keep up to ``trim_threshold`` bytes
    of freed heap in the process; True if glibc took both settings (False elsewhere: nothing changed)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"))
    except OSError:
        return False
    mallopt = getattr(libc, "mallopt", None)  # glibc only (musl has no such function)
    if mallopt is None:
        return False
    mmap_set = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    trim_set = bool(mallopt(_M_TRIM_THRESHOLD, trim_threshold))
    return mmap_set and trim_set
