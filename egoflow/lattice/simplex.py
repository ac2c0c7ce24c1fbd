"""Elevation onto the permutohedral lattice, the enclosing simplex and its barycentric weights.

Float32 arithmetic follows the reference bit for bit (golden README, "Lattice at one
scale"), and it does so on every device: the reference's float32 matmuls are
evaluated as the fused multiply-add chain the CPU sgemm performs, each step
computed in float64 and rounded to float32. A float64 product of two float32s is
exact, and IEEE division / multiplication rounded 64 -> 32 equals the float32
operation, so no BLAS, TF32 setting or CUDA scalar-division shortcut can change
the bits. Float64 inputs are computed in plain float64 (for gradient checks).
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import torch
from torch import Tensor


@functools.lru_cache(maxsize=None)
def _elevation_matrix(d: int) -> Tensor:
    # Column j spans direction j of the sum-zero plane, built in float32 like the reference
    # (1/sqrt((j+1)(j+2)) in float32; float64 then rounding differs in the last bit).
    n = torch.arange(1, d + 1, dtype=torch.float32)
    c = 1.0 / torch.sqrt(n * (n + 1))
    i = torch.arange(d + 1).unsqueeze(1)
    j = torch.arange(d).unsqueeze(0)
    return torch.where(i <= j, c, torch.where(i == j + 1, -n * c, torch.zeros(())))


def elevation_matrix(d: int = 3, dtype: torch.dtype = torch.float32, device=None) -> Tensor:
    """E, (d+1, d): orthonormal columns orthogonal to (1, ..., 1), as the reference's float32 values."""
    return _elevation_matrix(d).to(dtype=dtype, device=device)


def expected_std(d: int = 3) -> float:
    """sigma = (d+1)·sqrt(2/3): the reference's elevation scale."""
    return (d + 1) * (2.0 / 3.0) ** 0.5


def _round32(x: Tensor) -> Tensor:
    return x.to(torch.float32)


def _fma_chain(x: Tensor, matrix: Tensor) -> Tensor:
    """``x @ matrix.T`` for float32 as the fused multiply-add chain acc = fma(m_j, x_j, acc), j ascending."""
    x64, m64 = x.double(), matrix.double()
    acc = _round32(x64[:, :1] * m64[:, 0])
    for j in range(1, x.shape[1]):  # over the 3 or 4 coordinates, not over points
        acc = _round32(x64[:, j : j + 1] * m64[:, j] + acc.double())
    return acc


def elevate(points: Tensor) -> Tensor:
    """(P, d) positions (already times the scale factor) -> (P, d+1) elevated ``(E p)·sigma``. Differentiable."""
    d = points.shape[1]
    E = elevation_matrix(d, device=points.device)
    sigma = expected_std(d)
    if points.dtype == torch.float64:
        return points @ E.double().T * sigma
    return _round32(_fma_chain(points.float(), E).double() * float(torch.tensor(sigma, dtype=torch.float32)))


def reference_next_points(vertex_keys: Tensor, scale_factor: float, next_scale_factor: float,
                          dtype: torch.dtype = torch.float32) -> Tensor:
    """The reference's next-scale points: ``f' · Eᵀ(v / (sigma·f))`` for (H, d+1) integer keys -> (H, d).

    Float32 rounding here decides the reference's coarse lattices, so each step rounds
    exactly where the reference's does (golden README step 10).
    """
    d = vertex_keys.shape[1] - 1
    E = elevation_matrix(d, device=vertex_keys.device)
    if dtype == torch.float64:
        return (vertex_keys.double() / (expected_std(d) * scale_factor)) @ E.double() * next_scale_factor
    divisor = float(torch.tensor(expected_std(d) * scale_factor, dtype=torch.float32))
    y = _round32(vertex_keys.double() / divisor)
    p = _fma_chain(y, E.T)
    return _round32(p.double() * float(torch.tensor(next_scale_factor, dtype=torch.float32)))


def exact_next_elevated(vertex_keys: Tensor, scale_factor: float, next_scale_factor: float,
                        dtype: torch.dtype = torch.float32) -> Tensor:
    """The exact path: the next scale's elevated positions are ``(f'/f)·v`` (E Eᵀ = I on the sum-zero plane)."""
    return (vertex_keys.double() * (next_scale_factor / scale_factor)).to(dtype)


class Simplex(NamedTuple):
    el_minus_gr: Tensor   # (P, d+1) float: elevated position minus its remainder-0 point (keeps autograd)
    barycentric: Tensor   # (P, d+1) float, detached: weight of each vertex, >= 0, rows sum to 1
    remainder0: Tensor    # (d+1, P) int64: the remainder-0 point g (= vertex 0), coordinate-first
    rank: Tensor          # (d+1, P) int64: rank of each coordinate's residual (0 = largest)

    def vertex_keys_of(self, points: Tensor, k: Tensor) -> Tensor:
        """(n, d+1) keys of vertex k[j] of point points[j]: coordinate i is g_i + k, minus d+1 once rank_i >= d+1-k."""
        d1 = self.rank.shape[0]
        g, rank, k = self.remainder0[:, points], self.rank[:, points], k.unsqueeze(0)
        return (g + k - d1 * (rank >= d1 - k).to(torch.int64)).t()

    @property
    def vertex_keys(self) -> Tensor:
        """(d+1 vertices, d+1 coords, P) int64: the whole enclosing simplex of every point, vertex 0 = g."""
        d1 = self.rank.shape[0]
        k = torch.arange(d1, device=self.rank.device).view(-1, 1, 1)
        return self.remainder0.unsqueeze(0) + torch.where(self.rank.unsqueeze(0) < d1 - k, k, k - d1)


def ranks_by_comparison(residual: Tensor, g: Tensor) -> tuple[Tensor, Tensor]:
    """``(d+1, P)`` residuals ``x - g`` and ``g`` -> the remainder-0 point and the ranks, int64 ``(d+1, P)``.

    rank_i = #coords with a larger residual + #earlier coords with an equal one: a stable descending
    sort; then the point moves by d+1 in the coordinates that make its key sum to zero.
    """
    d1 = residual.shape[0]
    # One comparison per coordinate pair (j < i) decides both ranks.
    rank = torch.zeros(d1, residual.shape[1], dtype=torch.int64, device=residual.device)
    for j in range(d1):  # over coordinate pairs, not points
        for i in range(j + 1, d1):
            j_first = residual[j] >= residual[i]
            rank[i] += j_first
            rank[j] += ~j_first
    gi = g.long()
    q = gi.sum(dim=0) // d1  # exact: every g_i is a multiple of d+1
    down = (q > 0) & (rank >= d1 - q)
    up = (q < 0) & (rank < -q)
    shift = d1 * (up.long() - down.long())
    gi += shift
    rank += shift + q
    return gi, rank


def enclosing_simplex(elevated: Tensor, ranks: Callable[[Tensor, Tensor], tuple[Tensor, Tensor]] = ranks_by_comparison
                      ) -> Simplex:
    """Adams et al. (2010): nearest remainder-0 point, ranks (ties: lower coordinate ranks higher), simplex, weights.

    Works coordinate-first, (d+1, P), so every elementwise op runs over long contiguous
    rows (a trailing axis of 4 made them ~10x slower on the CPU). ``ranks``: how the ranks are found,
    :func:`ranks_by_comparison` or a compiled loop with its signature (``egoflow.lattice.hashing``).
    """
    d1 = elevated.shape[1]
    x = elevated.detach().t().contiguous()
    g = torch.round(x / d1) * d1  # half to even, as the reference
    gi, rank = ranks(x - g, g)
    el_minus_gr = elevated - gi.t().to(elevated.dtype)

    y = (x - gi.to(x.dtype))
    y_by_rank = torch.zeros_like(y).scatter_(0, rank, y)
    weights = torch.empty_like(y)
    weights[1:] = ((y_by_rank[:-1] - y_by_rank[1:]) / d1).flip(0)
    weights[0] = y_by_rank[-1] / d1 + (1 + (-y_by_rank[0]) / d1)
    return Simplex(el_minus_gr, weights.t(), gi, rank)
