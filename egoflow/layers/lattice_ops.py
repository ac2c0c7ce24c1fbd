"""Functional splat / blur / slice on the permutohedral lattice, channels-last, batch concatenated: the
one dispatch between the fast kernels and the naive ones.

Shapes (see egoflow.lattice.types): point features ``(P, C)``, vertex tables ``(H, C)``,
``barycentric`` / ``offsets`` ``(P, d+1)``, neighbour tables ``(H, T)`` with ``-1`` = absent.
Every op is differentiable w.r.t. features, weights and barycentric weights.

Two implementations compute the same values. The fast one (:mod:`egoflow.layers.fast`) applies cached
sparse matrices of the lattice; the naive one (:mod:`egoflow.layers.lattice_ops_naive`: gathers,
``index_add`` and matmuls) is the oracle the fast one is tested against and the baseline of
``egoflow bench train``. Every op takes ``implementation``: ``"fast"``, ``"naive"``, or ``"auto"`` (the
default), which :func:`choose` resolves from the inputs and from :func:`use_naive_ops`.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from collections.abc import Iterator
from typing import Literal, Optional

from torch import Tensor

from egoflow.layers import lattice_ops_naive as naive
from egoflow.layers.fast import kernels as fast
from egoflow.layers.lattice_ops_naive import DENSITY_EPS

Implementation = Literal["auto", "fast", "naive"]
BlurMethod = Literal["auto", "dense", "by_tap", "multiply_first"]

# A whole model on the naive kernels, for tests and benchmarks only (``egoflow bench train``'s plain path
# runs `egoflow test` under it, whose model is built inside): :func:`use_naive_ops` in code, this variable
# for a whole process. Read here and nowhere else.
NAIVE_OPS_ENV = "EGOFLOW_REFERENCE_OPS"
_naive = contextvars.ContextVar("egoflow_naive_ops", default=os.environ.get(NAIVE_OPS_ENV, "") == "1")


@contextlib.contextmanager
def use_naive_ops(enabled: bool = True) -> Iterator[None]:
    """Inside the block every lattice op called with ``implementation="auto"`` (splat, slice, blur, the
    correlation) runs the naive kernels (``enabled=False``: the fast ones, whatever the environment says)."""
    token = _naive.set(enabled)
    try:
        yield
    finally:
        _naive.reset(token)


def naive_ops_selected() -> bool:
    """Whether ``"auto"`` resolves to the naive kernels here (:func:`use_naive_ops`, ``EGOFLOW_REFERENCE_OPS``)."""
    return _naive.get()


def choose(implementation: Implementation, op: str, *, barycentric: Optional[Tensor] = None,
           chunked: bool = False) -> Literal["fast", "naive"]:
    """The kernel ``op`` runs: where every lattice op picks it.

    The fast kernels cannot take two kinds of call: a gradient w.r.t. the barycentric weights (their cached
    matrices hold the weights detached) and a chunked call (chunks are fresh views of the table, whose
    cached matrices would be rebuilt per call). ``"auto"`` gives those the naive kernels, and every call
    inside :func:`use_naive_ops`; ``"fast"`` refuses them (ValueError); ``"naive"`` is always naive.
    """
    if implementation not in ("auto", "fast", "naive"):
        raise ValueError(f"{op}: implementation must be 'auto', 'fast' or 'naive', got {implementation!r}")
    if implementation == "naive":
        return "naive"
    unfit = ("gradients w.r.t. the barycentric weights" if barycentric is not None and barycentric.requires_grad
             else "a chunked call" if chunked else None)
    if implementation == "fast":
        if unfit:
            raise ValueError(f"{op}: the fast kernels do not take {unfit}; use implementation='auto' or 'naive'")
        return "fast"
    return "naive" if unfit or naive_ops_selected() else "fast"


# Below this many multiply-adds per (vertex, tap) the per-tap path's 15 small matmuls and
# index bookkeeping cost more than the multiplies it skips for absent neighbours.
_BY_TAP_MIN_MACS = 4096


def splat(features: Tensor, barycentric: Tensor, offsets: Tensor, num_vertices: int, *,
          normalize: bool = True, implementation: Implementation = "auto") -> Tensor:
    """Scatter point features onto lattice vertices: ``(P, C) -> (H, C)``.

    Vertex h receives ``sum of barycentric[p, k] * features[p]`` over every (p, k) with
    ``offsets[p, k] == h``; with ``normalize`` that sum is divided by ``(sum of those weights + 1e-5)``.
    ``offsets`` must index existing vertices (never -1).
    """
    if choose(implementation, "splat", barycentric=barycentric) == "naive":
        return naive.splat(features, barycentric, offsets, num_vertices, normalize=normalize)
    return fast.splat(features, barycentric, offsets, num_vertices, normalize, DENSITY_EPS)


def slice_features(table: Tensor, barycentric: Tensor, offsets: Tensor, *,
                   implementation: Implementation = "auto") -> Tensor:
    """Interpolate vertex features at points: ``(H, C) -> (P, C)``, ``sum_k barycentric[p, k] * table[offsets[p, k]]``."""
    if choose(implementation, "slice", barycentric=barycentric) == "naive":
        return naive.slice_features(table, barycentric, offsets)
    return fast.slice_features(table, barycentric, offsets)


def blur(table: Tensor, neighbors: Tensor, weight: Tensor, bias: Optional[Tensor] = None, *,
         chunk_size: Optional[int] = None, method: BlurMethod = "auto",
         implementation: Implementation = "auto") -> Tensor:
    """Convolve a vertex table over lattice neighbourhoods: ``(H_src, C) -> (H, C_out)``.

    ``out[h] = bias + sum_t table[neighbors[h, t]] @ weight[t]``, absent neighbours (-1) reading zeros;
    ``weight`` is ``(T, C, C_out)`` in the tap order of ``neighbors``. ``chunk_size`` processes that
    many output vertices at a time (bounds memory; same values). ``method`` picks the kernel:
    ``dense`` (one matmul over all taps), ``by_tap`` (skips absent neighbours), ``multiply_first``
    (per-tap multiply on the source rows, then one sparse product: the fast kernel of narrow layers),
    ``auto`` by size: ``by_tap`` for wide layers, else ``multiply_first`` (``dense`` on the naive kernels,
    which have no ``multiply_first``: it is ``dense`` there too).
    """
    if neighbors.shape[1] != weight.shape[0] or table.shape[1] != weight.shape[1]:
        raise ValueError(f"blur: weight {tuple(weight.shape)} does not fit table {tuple(table.shape)} "
                         f"and neighbours {tuple(neighbors.shape)} (expected (T, C, C_out))")
    chunked = chunk_size is not None and chunk_size < neighbors.shape[0]
    kernels = choose(implementation, "blur", chunked=chunked)
    if method == "auto":
        wide = weight.shape[1] * weight.shape[2] >= _BY_TAP_MIN_MACS
        method = "by_tap" if wide else ("multiply_first" if kernels == "fast" else "dense")
    if kernels == "fast" and method in ("by_tap", "multiply_first"):
        kernel = fast.blur_by_tap if method == "by_tap" else fast.blur_multiply_first
        return kernel(table, neighbors, weight, bias)
    return naive.blur(table, neighbors, weight, bias, chunk_size=chunk_size,
                      method="dense" if method == "multiply_first" else method)
