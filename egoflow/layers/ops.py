"""Functional splat / blur / slice on the permutohedral lattice, channels-last, batch concatenated.

Shapes (see egoflow.lattice.types): point features ``(P, C)``, vertex tables ``(H, C)``,
``barycentric`` / ``offsets`` ``(P, d+1)``, neighbour tables ``(H, T)`` with ``-1`` = absent.
Every op is differentiable w.r.t. features, weights and barycentric weights.

Two implementations compute the same values. The fast one (default; ``egoflow.layers.fast_ops``)
applies cached sparse matrices of the lattice; the plain one (this module's ``*_reference`` kernels,
gathers, ``index_add`` and matmuls) is kept as the reference the fast one is tested against and the
baseline of ``egoflow bench train``. Select the plain one with :func:`use_reference_ops` (a context
manager) or for a whole process with the environment variable ``EGOFLOW_REFERENCE_OPS=1``.
Gradients w.r.t. barycentric weights and chunked calls always take the plain path.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from collections.abc import Iterator
from typing import Literal, Optional

import torch
from torch import Tensor

from egoflow.layers import fast_ops
from egoflow.precision import matmul_dtype

DENSITY_EPS = 1e-5  # the reference divides splatted features by (sum of weights + 1e-5)

BlurMethod = Literal["auto", "dense", "by_tap", "multiply_first"]

REFERENCE_OPS_ENV = "EGOFLOW_REFERENCE_OPS"
_reference = contextvars.ContextVar("egoflow_reference_ops", default=os.environ.get(REFERENCE_OPS_ENV, "") == "1")


@contextlib.contextmanager
def use_reference_ops(enabled: bool = True) -> Iterator[None]:
    """Inside the block every lattice op (splat, slice, blur, correlation) runs the plain reference
    kernels (``enabled=False``: the fast ones, whatever the environment says)."""
    token = _reference.set(enabled)
    try:
        yield
    finally:
        _reference.reset(token)


def reference_ops_enabled() -> bool:
    """Whether the plain reference kernels are selected here (:func:`use_reference_ops`, ``EGOFLOW_REFERENCE_OPS``)."""
    return _reference.get()

# Below this many multiply-adds per (vertex, tap) the per-tap path's 15 small matmuls and
# index bookkeeping cost more than the multiplies it skips for absent neighbours.
_BY_TAP_MIN_MACS = 4096


def splat(features: Tensor, barycentric: Tensor, offsets: Tensor, num_vertices: int, *,
          normalize: bool = True) -> Tensor:
    """Scatter point features onto lattice vertices: ``(P, C) -> (H, C)``.

    Vertex h receives ``sum of barycentric[p, k] * features[p]`` over every (p, k) with
    ``offsets[p, k] == h``; with ``normalize`` that sum is divided by ``(sum of those weights + 1e-5)``.
    ``offsets`` must index existing vertices (never -1).
    """
    if reference_ops_enabled() or barycentric.requires_grad:
        return splat_reference(features, barycentric, offsets, num_vertices, normalize=normalize)
    return fast_ops.splat(features, barycentric, offsets, num_vertices, normalize, DENSITY_EPS)


def splat_reference(features: Tensor, barycentric: Tensor, offsets: Tensor, num_vertices: int, *,
                    normalize: bool = True) -> Tensor:
    """:func:`splat`, plain kernel."""
    dtype = torch.promote_types(features.dtype, barycentric.dtype)
    out = features.new_zeros((num_vertices, features.shape[1]), dtype=dtype)
    # One scatter per simplex slot keeps the temporary at (P, C) instead of (P, d+1, C).
    for k in range(offsets.shape[1]):
        out = out.index_add(0, offsets[:, k], features * barycentric[:, k, None])
    if normalize:
        density = barycentric.new_zeros(num_vertices, dtype=dtype).index_add(
            0, offsets.reshape(-1), barycentric.reshape(-1))
        out = out / (density + DENSITY_EPS)[:, None]
    return out


def slice_features(table: Tensor, barycentric: Tensor, offsets: Tensor) -> Tensor:
    """Interpolate vertex features at points: ``(H, C) -> (P, C)``, ``sum_k barycentric[p, k] * table[offsets[p, k]]``."""
    if reference_ops_enabled() or barycentric.requires_grad:
        return slice_reference(table, barycentric, offsets)
    return fast_ops.slice_features(table, barycentric, offsets)


def slice_reference(table: Tensor, barycentric: Tensor, offsets: Tensor) -> Tensor:
    """:func:`slice_features`, plain kernel."""
    out = table.index_select(0, offsets[:, 0]) * barycentric[:, 0, None]
    for k in range(1, offsets.shape[1]):
        out = out + table.index_select(0, offsets[:, k]) * barycentric[:, k, None]
    return out


def gather_rows(table: Tensor, index: Tensor) -> Tensor:
    """``table[index]`` with zeros where ``index == -1`` (the reference's index shift onto a zero row)."""
    padded = torch.cat([table.new_zeros((1, table.shape[1])), table], dim=0)
    return padded.index_select(0, (index + 1).reshape(-1)).reshape(*index.shape, table.shape[1])


def _blur_dense(table: Tensor, neighbors: Tensor, weight: Tensor, bias: Optional[Tensor]) -> Tensor:
    """All taps in one matmul: gathered rows ``(H, T*C)`` times ``(T*C, C_out)``."""
    taps, channels, out_channels = weight.shape
    gathered = gather_rows(table, neighbors).reshape(neighbors.shape[0], taps * channels)
    flat_weight = weight.reshape(taps * channels, out_channels)
    return gathered @ flat_weight if bias is None else torch.addmm(bias, gathered, flat_weight)


def _blur_by_tap(table: Tensor, neighbors: Tensor, weight: Tensor, bias: Optional[Tensor]) -> Tensor:
    """One matmul per tap over the vertices whose neighbour exists: absent neighbours cost nothing.

    On sparse lattices (63% of the taps absent at scale 0 of the golden scene) this skips most of
    the multiply-adds of the dense path, and gathers only the present neighbours' rows.
    """
    num_vertices = neighbors.shape[0]
    dtype = torch.promote_types(table.dtype, weight.dtype)
    product = matmul_dtype(table.device, dtype)  # under autocast: gather and multiply in the half type
    if table.dtype != product or weight.dtype != product:
        table, weight = table.to(product), weight.to(product)
    out = table.new_zeros((num_vertices, weight.shape[2]), dtype=dtype)  # the taps summed in ``dtype``
    if bias is not None:
        out.add_(bias)
    # Every present (tap, vertex) pair, tap-major, gathered in one go: backward then scatters the
    # table gradient once instead of building a zero (H_src, C) tensor per tap.
    taps, rows = (neighbors >= 0).T.nonzero(as_tuple=True)
    gathered = table.index_select(0, neighbors[rows, taps])
    counts = torch.bincount(taps, minlength=weight.shape[0]).tolist()
    # unbind once: indexing weight[t] per tap would make backward build a weight-sized zero tensor per tap.
    # In-place accumulation is safe for autograd: no op's backward reads `out`. index_select /
    # index_add_ were 2-18x faster on CPU than advanced indexing / index_put_(accumulate) (torch 2.13).
    for tap_rows, tap_rows_gathered, tap_weight, count in zip(
            rows.split(counts), gathered.split(counts), weight.unbind(0), counts):
        if count == num_vertices and product == dtype:  # rows are then 0..H-1 in order
            out.addmm_(tap_rows_gathered, tap_weight)
        elif count == num_vertices:
            out.add_(tap_rows_gathered @ tap_weight)
        elif count > 0:
            out.index_add_(0, tap_rows, (tap_rows_gathered @ tap_weight).to(dtype))
    return out


def blur(table: Tensor, neighbors: Tensor, weight: Tensor, bias: Optional[Tensor] = None, *,
         chunk_size: Optional[int] = None, method: BlurMethod = "auto") -> Tensor:
    """Convolve a vertex table over lattice neighbourhoods: ``(H_src, C) -> (H, C_out)``.

    ``out[h] = bias + sum_t table[neighbors[h, t]] @ weight[t]``, absent neighbours (-1) reading zeros;
    ``weight`` is ``(T, C, C_out)`` in the tap order of ``neighbors``. ``chunk_size`` processes that
    many output vertices at a time (bounds memory; same values). ``method`` picks the kernel:
    ``dense`` (one matmul over all taps), ``by_tap`` (skips absent neighbours), ``multiply_first``
    (per-tap multiply on the source rows, then one sparse product: the fast kernel of narrow layers),
    ``auto`` by size: ``by_tap`` for wide layers, else ``multiply_first`` (``dense`` with the reference ops).
    """
    if neighbors.shape[1] != weight.shape[0] or table.shape[1] != weight.shape[1]:
        raise ValueError(f"blur: weight {tuple(weight.shape)} does not fit table {tuple(table.shape)} "
                         f"and neighbours {tuple(neighbors.shape)} (expected (T, C, C_out))")
    unchunked = chunk_size is None or chunk_size >= neighbors.shape[0]
    # Chunks are fresh views of the table: the fast kernels' cached matrices would be rebuilt per call.
    fast = unchunked and not reference_ops_enabled()
    if method == "auto":
        wide = weight.shape[1] * weight.shape[2] >= _BY_TAP_MIN_MACS
        method = "by_tap" if wide else ("multiply_first" if fast else "dense")
    if method == "multiply_first" and not fast:
        method = "dense"
    if fast and method in ("by_tap", "multiply_first"):
        kernel = fast_ops.blur_by_tap if method == "by_tap" else fast_ops.blur_multiply_first
        return kernel(table, neighbors, weight, bias)
    kernel = {"dense": _blur_dense, "by_tap": _blur_by_tap}[method]
    if unchunked:
        return kernel(table, neighbors, weight, bias)
    return torch.cat([kernel(table, part, weight, bias) for part in neighbors.split(chunk_size)], dim=0)
