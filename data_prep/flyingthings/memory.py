"""Keep freed heap memory in the process: the converter allocates ~10 MB of short-lived arrays per pair."""

from __future__ import annotations

import ctypes
import ctypes.util

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc mallopt parameters


def keep_freed_memory() -> None:
    """Let glibc reuse freed heap memory instead of returning it to the system after every array.

    By default glibc maps large arrays afresh and unmaps them when freed, and the ~2300 page faults
    per 960x540 pair cost a third of the back-projection time. Elsewhere than glibc this does nothing.
    """
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c")).mallopt
    except (OSError, AttributeError, TypeError):
        return
    mallopt(_M_MMAP_THRESHOLD, 256 << 20)
    mallopt(_M_TRIM_THRESHOLD, 512 << 20)
