"""Compiled loops (numba) that build the lattice's sparse operators from CPU tables in one pass each.

``egoflow.layers.sparse`` builds the same arrays in tensor ops on any device; on small tables their
fixed cost per op dominates a CPU training step, so CPU tables take these loops instead. Same arrays,
tested against the tensor ops.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _scatter_tap_rows(neighbors, num_sources, group, rows, filled):
    taps = neighbors.shape[1]
    for r in range(neighbors.shape[0]):
        position = r % group
        for t in range(taps):
            source = neighbors[r, t]
            if source < 0:
                continue
            slot = (source * taps + t) * group + position
            if filled[slot] != 0:
                return False
            filled[slot] = 1
            rows[slot] = r
    return True


def bounded_transpose_rows(neighbors: np.ndarray, num_sources: int, group: int, index_dtype, value_dtype
                           ) -> tuple[np.ndarray, np.ndarray] | None:
    """The rows (0 where empty) and 0/1 entries of the transposed tap matrix as a fixed-width table of
    ``group`` slots per (source, tap), slot ``(s·T + t)·group + r % group`` holding row r; None if two rows
    meet in one slot (the table breaks the bound, ``egoflow.layers.sparse._bounded_transpose``)."""
    size = num_sources * neighbors.shape[1] * group
    rows = np.zeros(size, dtype=index_dtype)
    filled = np.zeros(size, dtype=value_dtype)
    if not _scatter_tap_rows(neighbors, num_sources, group, rows, filled):
        return None
    return rows, filled
