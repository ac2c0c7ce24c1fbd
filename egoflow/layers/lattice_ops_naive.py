"""The naive lattice ops: gathers, ``index_add`` and dense matmuls, the oracle of the fast ones.

Each function computes what its namesake in :mod:`egoflow.layers.lattice_ops` computes, written as
directly as the definition allows; ``tests/test_fast_ops.py`` checks every fast kernel against its
twin here (values and gradients). They are also the plain path of ``egoflow bench train`` and the path
:mod:`egoflow.layers.lattice_ops` takes where the fast kernels do not apply (see ``fast_applies`` there).
Shapes as in :mod:`egoflow.layers.lattice_ops`.
"""

from __future__ import annotations

from typing import Literal, Optional

import torch
from torch import Tensor

from egoflow.precision import matmul_dtype

DENSITY_EPS = 1e-5  # the reference divides splatted features by (sum of weights + 1e-5)

NaiveBlurMethod = Literal["dense", "by_tap"]


def splat(features: Tensor, barycentric: Tensor, offsets: Tensor, num_vertices: int, *,
          normalize: bool = True) -> Tensor:
    """:func:`egoflow.layers.lattice_ops.splat`, one ``index_add`` per simplex slot."""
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
    """:func:`egoflow.layers.lattice_ops.slice_features`, one gather per simplex slot."""
    out = table.index_select(0, offsets[:, 0]) * barycentric[:, 0, None]
    for k in range(1, offsets.shape[1]):
        out = out + table.index_select(0, offsets[:, k]) * barycentric[:, k, None]
    return out


def gather_rows(table: Tensor, index: Tensor) -> Tensor:
    """``table[index]`` with zeros where ``index == -1`` (the reference's index shift onto a zero row)."""
    padded = torch.cat([table.new_zeros((1, table.shape[1])), table], dim=0)
    return padded.index_select(0, (index + 1).reshape(-1)).reshape(*index.shape, table.shape[1])


def blur_dense(table: Tensor, neighbors: Tensor, weight: Tensor, bias: Optional[Tensor]) -> Tensor:
    """All taps in one matmul: gathered rows ``(H, T*C)`` times ``(T*C, C_out)``."""
    taps, channels, out_channels = weight.shape
    gathered = gather_rows(table, neighbors).reshape(neighbors.shape[0], taps * channels)
    flat_weight = weight.reshape(taps * channels, out_channels)
    return gathered @ flat_weight if bias is None else torch.addmm(bias, gathered, flat_weight)


def blur_by_tap(table: Tensor, neighbors: Tensor, weight: Tensor, bias: Optional[Tensor]) -> Tensor:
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
         chunk_size: Optional[int] = None, method: NaiveBlurMethod = "dense") -> Tensor:
    """:func:`egoflow.layers.lattice_ops.blur` by ``method`` (``dense`` or ``by_tap``), ``chunk_size``
    output vertices at a time."""
    kernel = {"dense": blur_dense, "by_tap": blur_by_tap}[method]
    if chunk_size is None or chunk_size >= neighbors.shape[0]:
        return kernel(table, neighbors, weight, bias)
    return torch.cat([kernel(table, part, weight, bias) for part in neighbors.split(chunk_size)], dim=0)
