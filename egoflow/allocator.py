"""The CLI's option to keep freed CPU memory in a training or evaluation process
(``EGOFLOW_CPU_ALLOCATOR=keep``; the glibc settings: :mod:`egoflow.base.allocator`).

PyTorch's CPU allocator asks malloc for every tensor and frees it at once, and a lattice step
allocates and drops many tables of 1-10 MB: with glibc's defaults a tiny hybrid K = 5 training step
faults in 1-30 thousand pages, with the settings mostly fewer than 10 (a few thousand when a step
needs more memory than any before; docs/performance.md).

It is an option, off by default: fewer page faults did not make the step measurably faster on the
project's machine (``egoflow bench train`` measures it per case, docs/performance.md). The CLI applies
it once per process.
"""

from __future__ import annotations

import os

from egoflow.base.allocator import keep_freed_memory

ENV_VARIABLE = "EGOFLOW_CPU_ALLOCATOR"
# A training step's first-step peak is 0.2-0.5 GiB (docs/performance.md), all freed and reused by the
# next step; one process holds the run, so it may keep more than a converter worker.
TRIM_THRESHOLD = 1 << 30


def keep_freed_memory_if_asked(force: bool = False) -> bool:
    """Keep freed memory (up to :data:`TRIM_THRESHOLD`) if ``EGOFLOW_CPU_ALLOCATOR=keep`` or ``force``;
    True if glibc took the settings."""
    if not (force or os.environ.get(ENV_VARIABLE, "default").lower() == "keep"):
        return False
    return keep_freed_memory(TRIM_THRESHOLD)
