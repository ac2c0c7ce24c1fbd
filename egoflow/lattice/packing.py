"""Packing lattice keys into one int64, with a margin so that neighbour queries are one add.

Lattice coordinates sum to 0, so the first d of the d+1 determine a key. Each is
stored as a digit ``k_i - lo_i + margin`` in radix ``hi_i - lo_i + 2·margin + 1``;
the group (the sample of the batch) is the top digit. Because any offset with
``|o_i| <= margin`` keeps every digit inside its radix, ``pack(k + o) = pack(k) +
pack_offset(o)`` exactly and a query never leaks into another key or group.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from egoflow.base.errors import EgoflowError

PACKED_LIMIT = 2**62  # headroom below int64's 2^63 for the offset adds


class LatticeRangeError(EgoflowError, ValueError):
    """The lattice keys span too large a range to pack into int64."""


class KeyPacker:
    """Packs (..., d+1) keys of ``num_groups`` groups whose first d coordinates lie in [lo, hi]."""

    def __init__(self, lo: list[int], hi: list[int], margin: int, num_groups: int, device=None):
        radix = [h - l + 2 * margin + 1 for l, h in zip(lo, hi)]
        strides = [math.prod(radix[:i]) for i in range(len(radix))]
        self.group_stride = math.prod(radix)
        if num_groups * self.group_stride >= PACKED_LIMIT:
            spans = ", ".join(f"[{l}, {h}]" for l, h in zip(lo, hi))
            raise LatticeRangeError(
                f"lattice keys span {spans} (margin {margin}, {num_groups} clouds): "
                f"{num_groups} x {self.group_stride} packed keys exceed 2^62; the point cloud extent "
                f"times the scale factor is too large (or non-finite) for int64 keys"
            )
        self.margin = margin
        self._radix = torch.tensor(radix, dtype=torch.int64, device=device)
        self._base = torch.tensor([l - margin for l in lo], dtype=torch.int64, device=device)
        self._strides = torch.tensor(strides, dtype=torch.int64, device=device)

    @property
    def digit_base(self) -> Tensor:
        """(d,) int64: the value of each coordinate whose digit is 0."""
        return self._base

    @property
    def digit_strides(self) -> Tensor:
        """(d,) int64: the packed value of one unit of each coordinate."""
        return self._strides

    @property
    def digit_radix(self) -> Tensor:
        """(d,) int64: the number of values each digit holds."""
        return self._radix

    def pack(self, keys: Tensor, group: Tensor, coord_dim: int = -1) -> Tensor:
        """Int64 keys with their coordinates along ``coord_dim`` and broadcastable group ids -> packed keys."""
        d = self._strides.numel()
        coord_dim = coord_dim % keys.dim()
        shape = [1] * keys.dim()
        shape[coord_dim] = d
        digits = (keys.narrow(coord_dim, 0, d) - self._base.view(shape)) * self._strides.view(shape)
        return digits.sum(coord_dim) + group * self.group_stride

    def pack_simplices(self, remainder0: Tensor, rank: Tensor, group: Tensor) -> Tensor:
        """(d+1 vertices, P) packed keys of every point's simplex from g and ranks, (d+1, P) each.

        Vertex k = vertex k-1 + 1 in every coordinate, except the one of rank d+1-k, which
        drops by d: one gather and one add per vertex instead of packing (d+1)^2 coordinates.
        """
        d1 = rank.shape[0]
        strides = torch.cat([self._strides, self._strides.new_zeros(1)])  # the last coordinate is implied
        coords = torch.arange(d1, device=rank.device).unsqueeze(1).expand_as(rank)
        coord_of_rank = torch.empty_like(rank).scatter_(0, rank, coords)
        packed = torch.empty_like(rank)
        packed[0] = self.pack(remainder0, group, coord_dim=0)
        step_all = int(self._strides.sum())
        for k in range(1, d1):  # over the d+1 vertices, not the points
            packed[k] = packed[k - 1] + step_all - d1 * strides.take(coord_of_rank[d1 - k])
        return packed

    def pack_shifted(self, keys: Tensor, group: Tensor, offsets: Tensor, missing: int) -> Tensor:
        """(K, d+1) keys of any range and (T, d+1) offsets -> (T, K) packed keys + offsets, ``missing``
        where a digit of key + offset falls outside its radix.

        For keys another cloud's packer was fitted to: such a query is outside this packer's range, so
        it is in no table packed with it, and packing it anyway would alias another key. Packing is
        linear in the digits, so a valid query is the key's packed value plus the offset's.
        """
        d = self._strides.numel()
        offsets = offsets[:, :d].to(keys.device)
        digits = keys[:, :d] - self._base                                            # (K, d)
        packed = (digits * self._strides).sum(-1) + group * self.group_stride
        queries = (offsets * self._strides).sum(-1).unsqueeze(1) + packed.unsqueeze(0)  # (T, K)
        # Only keys near the range's edge can leave it: check their queries digit by digit.
        near_edge = ((digits + offsets.amin(0) < 0) | (digits + offsets.amax(0) >= self._radix)).any(-1)
        edge = near_edge.nonzero().squeeze(1)
        if edge.numel():
            shifted = digits[edge].unsqueeze(0) + offsets.unsqueeze(1)                # (T, E, d)
            outside = ((shifted < 0) | (shifted >= self._radix)).any(-1)
            queries[:, edge] = queries[:, edge].masked_fill(outside, missing)
        return queries

    def pack_offsets(self, offsets: Tensor) -> Tensor:
        """(T, d+1) lattice offsets with ``|o_i| <= margin`` -> (T,) int64 to add to packed keys."""
        d = self._strides.numel()
        if offsets.numel() and int(offsets[:, :d].abs().max()) > self.margin:
            raise ValueError(f"offset beyond the packing margin {self.margin}")
        return (offsets[:, :d].to(self._strides.device) * self._strides).sum(-1)

    @classmethod
    def for_simplices(cls, remainder0: Tensor, rank: Tensor, margin: int, num_groups: int) -> "KeyPacker":
        """Fit the digit ranges to every simplex vertex: coordinate i spans [g_i - rank_i, g_i + d - rank_i]."""
        d = rank.shape[0] - 1
        low = (remainder0[:d] - rank[:d]).amin(dim=1)
        high = (remainder0[:d] - rank[:d]).amax(dim=1) + d
        bounds = torch.stack([low, high]).tolist()  # host sync
        return cls(bounds[0], bounds[1], margin, num_groups, device=rank.device)
