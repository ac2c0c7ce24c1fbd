"""Random lattice tables for the layer tests: not symmetric and with absent neighbours, unlike a real lattice."""

from __future__ import annotations

import torch

from egoflow.lattice.types import CloudLattice, LatticeScale

TAPS = 15


def random_table(rows: int, taps: int, targets: int, gen: torch.Generator, missing: float = 0.4,
                 identity_first: bool = True) -> torch.Tensor:
    """(rows, taps) indices into [0, targets), about `missing` of them -1; column 0 = row itself if asked."""
    table = torch.randint(0, targets, (rows, taps), generator=gen)
    table[torch.rand(rows, taps, generator=gen) < missing] = -1
    if identity_first:
        table[:, 0] = torch.arange(rows)
    return table


def random_cloud(points: int, vertices: int, gen: torch.Generator, device: str,
                 dtype=torch.float64) -> CloudLattice:
    """Barycentric rows sum to 1 and stay away from 0; every vertex is hit by some point."""
    weights = torch.rand(points, 4, generator=gen, dtype=dtype) + 0.2
    offsets = torch.randint(0, vertices, (points, 4), generator=gen)
    offsets.view(-1)[torch.randperm(points * 4, generator=gen)[:vertices]] = torch.arange(vertices)
    return CloudLattice(
        barycentric=(weights / weights.sum(1, keepdim=True)).to(device), offsets=offsets.to(device),
        el_minus_gr=torch.zeros(points, 4, dtype=dtype, device=device),
        blur_neighbors=random_table(vertices, TAPS, vertices, gen).to(device),
        keys=torch.zeros(vertices, 4, dtype=torch.int64, device=device),
        point_batch=torch.zeros(points, dtype=torch.int64, device=device),
        vertex_batch=torch.zeros(vertices, dtype=torch.int64, device=device),
        vertex_counts=torch.tensor([vertices], device=device))


def random_scale(points1: int, vertices1: int, vertices2: int, gen: torch.Generator, device: str) -> LatticeScale:
    return LatticeScale(
        scale_factor=1.0, pc1=random_cloud(points1, vertices1, gen, device),
        pc2=random_cloud(vertices2, vertices2, gen, device),
        corr_pc1=random_table(vertices1, TAPS, vertices1, gen).to(device),
        corr_pc2=random_table(vertices1 * TAPS, TAPS, vertices2, gen, identity_first=False)
        .reshape(vertices1, TAPS, TAPS).to(device))
