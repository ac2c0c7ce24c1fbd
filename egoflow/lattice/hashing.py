"""An open-addressing hash table of packed lattice keys, compiled with numba, for CPU tensors.

The lattice of a batch is a set of packed int64 keys (``egoflow.lattice.packing``), numbered in order of
first occurrence, with neighbour and correlation queries looked up by key. The plain path does that with
a sort of the keys and binary searches (``egoflow.lattice.build``), a few dozen tensor ops per lattice
scale; on small clouds their fixed cost is most of a training step. This table does each in one compiled
loop: one pass inserts the entries and numbers the keys, one pass answers the queries. Same numbering,
same answers (tested against the sorted path). Keys are non-negative; a query that is not a key (the
misses, and ``MISS_KEY``) answers -1.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from torch import Tensor

_EMPTY = -1
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # Fibonacci hashing: the top bits of key * 2^64 / phi


@numba.njit(cache=True, nogil=True)
def _slot(key: np.int64, shift: np.uint64) -> np.int64:
    return np.int64((np.uint64(key) * _GOLDEN) >> shift)


@numba.njit(cache=True, nogil=True)
def _insert(entries, bits):
    capacity = 1 << bits
    shift = np.uint64(64 - bits)
    mask = capacity - 1
    keys = np.full(capacity, _EMPTY, dtype=np.int64)
    ids = np.empty(capacity, dtype=np.int64)
    entry_id = np.empty(entries.size, dtype=np.int64)
    first = np.empty(entries.size, dtype=np.int64)
    count = 0
    for e in range(entries.size):
        key = entries[e]
        slot = _slot(key, shift)
        while True:
            held = keys[slot]
            if held == key:
                entry_id[e] = ids[slot]
                break
            if held == _EMPTY:
                keys[slot] = key
                ids[slot] = count
                first[count] = e
                entry_id[e] = count
                count += 1
                break
            slot = (slot + 1) & mask
    return entry_id, first[:count].copy(), keys, ids


@numba.njit(cache=True, nogil=True)
def _lookup(keys, ids, queries, bits):
    shift = np.uint64(64 - bits)
    mask = (1 << bits) - 1
    out = np.empty(queries.size, dtype=np.int64)
    for q in range(queries.size):
        key = queries[q]
        slot = _slot(key, shift)
        out[q] = -1
        while True:
            held = keys[slot]
            if held == key:
                out[q] = ids[slot]
                break
            if held == _EMPTY:
                break
            slot = (slot + 1) & mask
    return out


class KeyTable:
    """The distinct keys of ``entries`` (a CPU int64 tensor of non-negative packed keys), numbered in order of
    first occurrence: ``entry_id`` (the number of each entry's key), ``first_entry`` (each number's first
    entry), ``num``; :meth:`find` numbers queries."""

    def __init__(self, entries: Tensor):
        flat = entries.contiguous().view(-1).numpy()
        # At most half full: short probe runs whatever the keys' pattern.
        self._bits = max(4, int(2 * max(flat.size, 1) - 1).bit_length())
        entry_id, first, self._keys, self._ids = _insert(flat, self._bits)
        self.entry_id = torch.from_numpy(entry_id).view(entries.shape)
        self.first_entry = torch.from_numpy(first)
        self.num = first.size

    def find(self, queries: Tensor) -> Tensor:
        """The number of each query's key (any shape), -1 where it is not a key."""
        found = _lookup(self._keys, self._ids, queries.contiguous().view(-1).numpy(), self._bits)
        return torch.from_numpy(found).view(queries.shape)
