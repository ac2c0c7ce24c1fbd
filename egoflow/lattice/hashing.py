"""The CPU's lattice build in compiled loops (numba): a hash table of packed keys and the simplices' integer work.

The lattice of a batch is a set of packed int64 keys (``egoflow.lattice.packing``), numbered in order of
first occurrence, with neighbour and correlation queries looked up by key. The plain path does that with
a sort of the keys and binary searches (``egoflow.lattice.build``), and the ranks and packing in tensor
ops (``egoflow.lattice.simplex``, ``egoflow.lattice.packing``): a few dozen tensor ops per lattice scale,
whose fixed cost is most of a small cloud's build. Here each is one loop: one pass inserts the entries
and numbers the keys, one pass answers a table's queries, one pass ranks, one packs. Same numbering, same
answers (tested against the tensor ops). Keys are non-negative; a query that is not a key answers -1.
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
    return entry_id, first[:count].copy()


@numba.njit(cache=True, nogil=True)
def _compact(keys, bits):
    """A table of just ``keys`` (distinct, numbered by position) at most half full: the insertion table is
    sized for every entry, several times the vertices, and lookups (many per vertex) stay in cache."""
    capacity = 1 << bits
    shift, mask = np.uint64(64 - bits), capacity - 1
    table = np.full(capacity, _EMPTY, dtype=np.int64)
    ids = np.empty(capacity, dtype=np.int64)
    for n in range(keys.size):
        slot = _slot(keys[n], shift)
        while table[slot] != _EMPTY:
            slot = (slot + 1) & mask
        table[slot] = keys[n]
        ids[slot] = n
    return table, ids


@numba.njit(cache=True, nogil=True)
def _find(keys, ids, key, shift, mask):
    slot = _slot(key, shift)
    while True:
        held = keys[slot]
        if held == key:
            return ids[slot]
        if held == _EMPTY:
            return -1
        slot = (slot + 1) & mask


@numba.njit(cache=True, nogil=True)
def _lookup(keys, ids, queries, bits):
    shift, mask = np.uint64(64 - bits), (1 << bits) - 1
    out = np.empty(queries.size, dtype=np.int64)
    for q in range(queries.size):
        out[q] = _find(keys, ids, queries[q], shift, mask)
    return out


@numba.njit(cache=True, nogil=True)
def _neighbors(keys, ids, bits, vertex_packed, shifts, searched, mirrored):
    """(H, T): the number of vertex h + offset t, -1 where absent. Offsets come in +/- pairs and a + o = b
    exactly when b - o = a, so one tap of each pair is looked up and its hit fills the other."""
    shift, mask = np.uint64(64 - bits), (1 << bits) - 1
    count = vertex_packed.size
    out = np.full((count, shifts.size), -1, dtype=np.int64)
    for h in range(count):
        out[h, 0] = h
    for h in range(count):
        for s in range(searched.size):
            found = _find(keys, ids, vertex_packed[h] + shifts[searched[s]], shift, mask)
            if found >= 0:
                out[h, searched[s]] = found
                out[found, mirrored[s]] = h
    return out


@numba.njit(cache=True, nogil=True)
def _shifted_lookup(keys, ids, bits, vertex_keys, vertex_group, base, strides, radix, group_stride, offsets):
    """(H, T): for each vertex (keys of another packing) the number of key + offsets[t] in this table, -1 where
    absent or outside this packing's range (``KeyPacker.pack_shifted``'s misses)."""
    shift, mask = np.uint64(64 - bits), (1 << bits) - 1
    count, d = vertex_keys.shape[0], base.size
    out = np.empty((count, offsets.shape[0]), dtype=np.int64)
    for h in range(count):
        for o in range(offsets.shape[0]):
            packed = vertex_group[h] * group_stride
            inside = True
            for i in range(d):
                digit = vertex_keys[h, i] + offsets[o, i] - base[i]
                if digit < 0 or digit >= radix[i]:
                    inside = False
                    break
                packed += digit * strides[i]
            out[h, o] = _find(keys, ids, packed, shift, mask) if inside else -1
    return out


def _bits_for(count: int) -> int:
    """log2 of a power-of-two capacity at least twice ``count``."""
    return max(4, int(2 * max(count, 1) - 1).bit_length())


class KeyTable:
    """The distinct keys of ``entries`` (a CPU int64 tensor of non-negative packed keys), numbered in order of
    first occurrence: ``entry_id`` (the number of each entry's key), ``first_entry`` (each number's first
    entry), ``keys`` (each number's key), ``num``; :meth:`find` numbers queries."""

    def __init__(self, entries: Tensor):
        flat = entries.contiguous().view(-1).numpy()
        # At most half full: short probe runs whatever the keys' pattern.
        entry_id, first = _insert(flat, _bits_for(flat.size))
        self.entry_id = torch.from_numpy(entry_id).view(entries.shape)
        self.first_entry = torch.from_numpy(first)
        self.num = first.size
        self.keys = torch.from_numpy(flat[first])
        self._bits = _bits_for(self.num)
        self._lookup_table: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        """The compacted lookup table, built at the first query (a table only numbered, as the correlation's
        displaced keys are, never needs it)."""
        if self._lookup_table is None:
            self._lookup_table = _compact(self.keys.numpy(), self._bits)
        return self._lookup_table

    def find(self, queries: Tensor) -> Tensor:
        """The number of each query's key (any shape), -1 where it is not a key."""
        found = _lookup(*self._table, queries.contiguous().view(-1).numpy(), self._bits)
        return torch.from_numpy(found).view(queries.shape)

    def neighbors(self, shifts: Tensor, searched: Tensor, mirrored: Tensor) -> Tensor:
        """(H, T) number of ``keys[h] + shifts[t]``, -1 where absent; ``shifts[0]`` must be 0 and
        ``shifts[mirrored[s]] == -shifts[searched[s]]`` for every other tap (one of each pair searched)."""
        return torch.from_numpy(_neighbors(*self._table, self._bits, self.keys.numpy(), shifts.numpy(),
                                           searched.numpy(), mirrored.numpy()))

    def find_shifted(self, vertex_keys: Tensor, vertex_group: Tensor, packer, offsets: Tensor) -> Tensor:
        """(H, T) number of ``vertex_keys[h] + offsets[t]`` packed by ``packer`` (this table's packing; the keys
        may come from another), -1 where absent or outside the packing's range."""
        return torch.from_numpy(_shifted_lookup(
            *self._table, self._bits, vertex_keys.contiguous().numpy(), vertex_group.contiguous().numpy(),
            packer.digit_base.numpy(), packer.digit_strides.numpy(), packer.digit_radix.numpy(), packer.group_stride,
            offsets.contiguous().numpy()))


# --- the integer work of a scale's simplices, one loop each (egoflow.lattice.simplex does it in tensor ops) ---


@numba.njit(cache=True, nogil=True)
def _ranks(residual, g):
    """Adams et al.'s ranks and remainder-0 point from ``residual = x - g`` and ``g`` (both (d+1, P) float,
    ``g`` the multiples of d+1 nearest to x): the same ``gi``, ``rank`` as ``egoflow.lattice.simplex``."""
    d1, points = residual.shape
    gi = np.empty((d1, points), dtype=np.int64)
    rank = np.empty((d1, points), dtype=np.int64)
    for p in range(points):
        total = 0
        for i in range(d1):
            gi[i, p] = np.int64(g[i, p])
            total += gi[i, p]
            r = 0
            for j in range(d1):  # a stable descending sort: ties rank the lower coordinate first
                if (j < i and residual[j, p] >= residual[i, p]) or (j > i and residual[j, p] > residual[i, p]):
                    r += 1
            rank[i, p] = r
        q = total // d1
        for i in range(d1):
            shift = 0
            if q > 0 and rank[i, p] >= d1 - q:
                shift = -d1
            elif q < 0 and rank[i, p] < -q:
                shift = d1
            gi[i, p] += shift
            rank[i, p] += shift + q
    return gi, rank


@numba.njit(cache=True, nogil=True)
def _vertex_range(gi, rank):
    d1, points = gi.shape
    lo = np.full(d1 - 1, np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full(d1 - 1, np.iinfo(np.int64).min, dtype=np.int64)
    for p in range(points):
        for i in range(d1 - 1):
            low = gi[i, p] - rank[i, p]
            lo[i] = min(lo[i], low)
            hi[i] = max(hi[i], low + d1 - 1)
    return lo, hi


@numba.njit(cache=True, nogil=True)
def _vertex_key(gi, rank, p, k, i):
    d1 = gi.shape[0]
    return gi[i, p] + k - (d1 if rank[i, p] >= d1 - k else 0)


@numba.njit(cache=True, nogil=True)
def _pack_entries(gi, rank, group, base, strides, group_stride):
    """(P·(d+1),) packed keys of every point's simplex vertices, point-major (``KeyPacker.pack_simplices``)."""
    d1, points = gi.shape
    out = np.empty(points * d1, dtype=np.int64)
    for p in range(points):
        for k in range(d1):
            packed = group[p] * group_stride
            for i in range(d1 - 1):
                packed += (_vertex_key(gi, rank, p, k, i) - base[i]) * strides[i]
            out[p * d1 + k] = packed
    return out


@numba.njit(cache=True, nogil=True)
def _entry_keys(gi, rank, entries):
    """(n, d+1) keys of the simplex vertices ``entries`` (entry p·(d+1) + k: vertex k of point p)."""
    d1 = gi.shape[0]
    out = np.empty((entries.size, d1), dtype=np.int64)
    for n in range(entries.size):
        p, k = entries[n] // d1, entries[n] % d1
        for i in range(d1):
            out[n, i] = _vertex_key(gi, rank, p, k, i)
    return out


def simplex_ranks(residual: Tensor, g: Tensor) -> tuple[Tensor, Tensor]:
    """CPU ``(d+1, P)`` residuals and remainder-0 candidates -> ``gi``, ``rank`` (int64, (d+1, P)), as
    ``egoflow.lattice.simplex.ranks_by_comparison``."""
    gi, rank = _ranks(residual.contiguous().numpy(), g.contiguous().numpy())
    return torch.from_numpy(gi), torch.from_numpy(rank)


def vertex_range(gi: Tensor, rank: Tensor) -> tuple[list[int], list[int]]:
    """The range ``[lo, hi]`` of the simplex vertices' first d coordinates (what ``KeyPacker.for_simplices``
    fits), in one pass."""
    lo, hi = _vertex_range(gi.numpy(), rank.numpy())
    return lo.tolist(), hi.tolist()


def pack_entries(gi: Tensor, rank: Tensor, group: Tensor, base: Tensor, strides: Tensor, group_stride: int) -> Tensor:
    """Packed keys of every point's simplex vertices, entry p·(d+1) + k (the insertion order)."""
    return torch.from_numpy(_pack_entries(gi.numpy(), rank.numpy(), group.contiguous().numpy(), base.numpy(),
                                          strides.numpy(), group_stride))


def entry_keys(gi: Tensor, rank: Tensor, entries: Tensor) -> Tensor:
    """(n, d+1) lattice keys of the simplex vertices ``entries``."""
    return torch.from_numpy(_entry_keys(gi.numpy(), rank.numpy(), entries.contiguous().numpy()))
