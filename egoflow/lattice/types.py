"""The data structures the lattice builder produces and the BCL layers consume.

Batching: the clouds of a batch are *concatenated* (per-sample offsets, no
padding). Points of sample b come before those of sample b+1, and so do its
lattice vertices; every index below is global over the batch, so a layer never
needs to know the batch size and clouds of different sizes share one batch.
Features travel channels-last: ``(P, C)`` over points, ``(H, C)`` over
lattice vertices.

The points of scale s+1 are the vertices of scale s, in vertex order, so
``pyramid.scales[s + 1].pc1.num_points == pyramid.scales[s].pc1.num_vertices``.

Index tables use ``-1`` for "no such vertex"; layers read zeros there (the
reference's index shift with a zero column in front).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
from torch import Tensor


@dataclass
class CloudLattice:
    """One cloud at one scale, for the whole batch."""

    barycentric: Tensor      # (P, d+1) float: weight of simplex vertex k of point p (rows sum to 1)
    offsets: Tensor          # (P, d+1) int64: index in [0, H) of simplex vertex k of point p
    el_minus_gr: Tensor      # (P, d+1) float: elevated position minus its remainder-0 point (input feature)
    blur_neighbors: Tensor   # (H, T_blur) int64: index of vertex h + offset_j, -1 if absent; column 0 = h
    keys: Tensor             # (H, d+1) int64: integer lattice coordinates of vertex h
    point_batch: Tensor      # (P,) int64: sample of each point
    vertex_batch: Tensor     # (H,) int64: sample of each vertex
    vertex_counts: Tensor    # (B,) int64: vertices per sample

    @property
    def num_points(self) -> int:
        return self.barycentric.shape[0]

    @property
    def num_vertices(self) -> int:
        return self.keys.shape[0]


class LatticeScale:
    """Both clouds at one scale, with the correlation tables where the scale has a correlation.

    ``corr_pc1`` (H1, T_patch) int64: pc1 vertex index of (pc1 vertex h + offset_j); None without correlation.
    ``corr_pc2`` (H1, T_disp, T_patch) int64: pc2 vertex index of (pc1 vertex h + offset_j + offset_i).
    It may be given factored instead: the distinct displaced keys u = h + offset_i numbered in order of first
    occurrence, ``corr_displaced`` (H1, T_disp) int64 the number of each, ``corr_patches`` (U, T_patch) int64
    the pc2 vertex index of u + offset_j, and corr_pc2 == corr_patches[corr_displaced], made when first read.
    Neighbouring vertices share displaced keys: U is ~3 H1, so the patches hold ~4x fewer entries.
    """

    def __init__(self, scale_factor: float, pc1: CloudLattice, pc2: CloudLattice, corr_pc1: Optional[Tensor] = None,
                 corr_pc2: Optional[Tensor] = None, corr_displaced: Optional[Tensor] = None,
                 corr_patches: Optional[Tensor] = None):
        if corr_pc2 is not None and corr_patches is not None:
            raise ValueError("LatticeScale: give corr_pc2 or its factors (corr_displaced, corr_patches), not both")
        if (corr_displaced is None) != (corr_patches is None):
            raise ValueError("LatticeScale: corr_displaced and corr_patches come together")
        self.scale_factor, self.pc1, self.pc2, self.corr_pc1 = scale_factor, pc1, pc2, corr_pc1
        self._corr_pc2, self._factors = corr_pc2, None if corr_patches is None else (corr_displaced, corr_patches)

    @property
    def corr_pc2(self) -> Optional[Tensor]:
        if self._corr_pc2 is None and self._factors is not None:
            displaced, patches = self._factors
            self._corr_pc2 = patches.index_select(0, displaced.reshape(-1)).view(*displaced.shape, -1)
        return self._corr_pc2

    @property
    def correlation_taps(self) -> Optional[tuple[int, int]]:
        """(T_disp, T_patch) of the correlation tables (None without), without making corr_pc2."""
        if self._factors is not None:
            return self._factors[0].shape[1], self._factors[1].shape[1]
        return None if self._corr_pc2 is None else tuple(self._corr_pc2.shape[1:])

    def correlation_patches(self) -> tuple[Tensor, Tensor]:
        """``(corr_displaced, corr_patches)``: as given, or corr_pc2's distinct rows (numbered in sorted order)
        and the row of each (pc1 vertex, displacement), computed once."""
        if self._factors is None:
            if self._corr_pc2 is None:
                raise ValueError("this lattice scale has no correlation tables")
            n, displacements, patch = self._corr_pc2.shape
            rows, inverse = torch.unique(self._corr_pc2.reshape(-1, patch), dim=0, return_inverse=True)
            self._factors = (inverse.view(n, displacements), rows)
        return self._factors

    def __repr__(self) -> str:
        tables = "factored" if self._factors is not None else "full" if self._corr_pc2 is not None else "none"
        return (f"LatticeScale(scale_factor={self.scale_factor}, pc1={self.pc1.num_vertices} vertices, "
                f"pc2={self.pc2.num_vertices} vertices, correlation tables: {tables})")


@dataclass
class LatticePyramid:
    """Every scale of the configured table, finest first."""

    scales: list[LatticeScale]
    batch_size: int

    def __len__(self) -> int:
        return len(self.scales)

    def __getitem__(self, s: int) -> LatticeScale:
        return self.scales[s]
