"""Compiled loops (numba) that build the lattice's sparse operators from CPU tables in one pass each.

``egoflow.layers.fast.operators`` builds the same arrays in tensor ops on any device; on small tables their
fixed cost per op dominates a CPU training step, so CPU tables take these loops instead. Same arrays,
tested against the tensor ops.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _scatter_tap_rows(neighbors, rows, filled):
    taps = neighbors.shape[1]
    for r in range(neighbors.shape[0]):
        for t in range(taps):
            source = neighbors[r, t]
            if source < 0:
                continue
            slot = source * taps + t
            if filled[slot] != 0:
                return False
            filled[slot] = 1
            rows[slot] = r
    return True


def bounded_transpose_rows(neighbors: np.ndarray, num_sources: int, index_dtype, value_dtype
                           ) -> tuple[np.ndarray, np.ndarray] | None:
    """The rows (0 where empty) and 0/1 entries of the transposed tap matrix, one slot per (source, tap):
    slot ``s·T + t`` holds the row reaching source s at tap t; None if two rows reach one (the table breaks
    the bound, ``egoflow.layers.fast.operators._bounded_transpose``)."""
    size = num_sources * neighbors.shape[1]
    rows = np.zeros(size, dtype=index_dtype)
    filled = np.zeros(size, dtype=value_dtype)
    if not _scatter_tap_rows(neighbors, rows, filled):
        return None
    return rows, filled


@numba.njit(cache=True, nogil=True)
def _tap_columns(neighbors, cols, values):
    taps = neighbors.shape[1]
    for r in range(neighbors.shape[0]):
        for t in range(taps):
            source = neighbors[r, t]
            if source >= 0:
                cols[r, t] = source * taps + t
                values[r, t] = 1
            else:
                cols[r, t] = t
                values[r, t] = 0


def tap_columns(neighbors: np.ndarray, index_dtype, value_dtype) -> tuple[np.ndarray, np.ndarray]:
    """The tap matrix's columns ``max(nb, 0)·T + t`` and its 0/1 entries (``egoflow.layers.fast.operators.tap_operator``)."""
    cols = np.empty(neighbors.shape, dtype=index_dtype)
    values = np.empty(neighbors.shape, dtype=value_dtype)
    _tap_columns(neighbors, cols, values)
    return cols, values


@numba.njit(cache=True, nogil=True)
def _column_order(cols, num_cols, crow_t, order):
    for e in range(cols.size):
        crow_t[cols[e] + 1] += 1
    for c in range(num_cols):
        crow_t[c + 1] += crow_t[c]
    slot = crow_t[:-1].copy()
    for e in range(cols.size):  # a counting sort: the entries of a column in entry order
        order[slot[cols[e]]] = e
        slot[cols[e]] += 1


def column_order(cols: np.ndarray, num_cols: int, index_dtype) -> tuple[np.ndarray, np.ndarray]:
    """The transpose's row pointers (entries per column, summed) and the entries in stable column order, for a
    matrix whose entries have columns ``cols`` (``egoflow.layers.fast.operators.SparseOperator.from_rows``)."""
    crow_t = np.zeros(num_cols + 1, dtype=index_dtype)
    order = np.empty(cols.size, dtype=np.int64)
    _column_order(cols, num_cols, crow_t, order)
    return crow_t, order


@numba.njit(cache=True, nogil=True)
def _point_tables(offsets, weights, num_vertices, eps, crow_t, rows_t, weights_t, normalised, normalised_t):
    points, corners = offsets.shape
    density = np.zeros(num_vertices, dtype=weights.dtype)
    counts = np.zeros(num_vertices + 1, dtype=np.int64)
    for e in range(points * corners):
        vertex = offsets.flat[e]
        density[vertex] += weights[e]
        counts[vertex + 1] += 1
    for v in range(num_vertices):
        counts[v + 1] += counts[v]
        crow_t[v + 1] = counts[v + 1]
    crow_t[0] = 0
    for e in range(points * corners):  # a counting sort by vertex: entries of a vertex in entry order
        vertex = offsets.flat[e]
        normalised[e] = weights[e] / (density[vertex] + eps[0])
        slot = counts[vertex]
        counts[vertex] += 1
        rows_t[slot] = e // corners
        weights_t[slot] = weights[e]
        normalised_t[slot] = normalised[e]


def point_tables(offsets: np.ndarray, weights: np.ndarray, num_vertices: int, eps: float, index_dtype):
    """The slice matrix's entries normalised by each vertex's ``(sum of weights + eps)``, and both matrices'
    transposes as CSR arrays (row pointers, columns, plain and normalised entries), by a counting sort of
    the entries by vertex (``egoflow.layers.fast.operators.point_operators``)."""
    size = weights.size
    crow_t = np.empty(num_vertices + 1, dtype=index_dtype)
    rows_t = np.empty(size, dtype=index_dtype)
    weights_t, normalised, normalised_t = (np.empty(size, dtype=weights.dtype) for _ in range(3))
    _point_tables(offsets, weights, num_vertices, np.array([eps], dtype=weights.dtype), crow_t, rows_t, weights_t,
                  normalised, normalised_t)
    return normalised, crow_t, rows_t, weights_t, normalised_t
