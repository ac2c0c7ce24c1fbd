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


@dataclass
class LatticeScale:
    """Both clouds at one scale, with the correlation tables where the scale has a correlation."""

    scale_factor: float
    pc1: CloudLattice
    pc2: CloudLattice
    # (H1, T_patch) int64: pc1 vertex index of (pc1 vertex h + offset_j); None without correlation.
    corr_pc1: Optional[Tensor] = None
    # (H1, T_disp, T_patch) int64: pc2 vertex index of (pc1 vertex h + offset_j + offset_i); None without.
    corr_pc2: Optional[Tensor] = None


@dataclass
class LatticePyramid:
    """Every scale of the configured table, finest first."""

    scales: list[LatticeScale]
    batch_size: int

    def __len__(self) -> int:
        return len(self.scales)

    def __getitem__(self, s: int) -> LatticeScale:
        return self.scales[s]
