"""The fast kernels of the lattice ops: the same values as their naive twins of
``egoflow.layers.lattice_ops_naive``, computed as cached sparse products (``egoflow.layers.fast.operators``)
with dense matmuls around them.

Two changes of order, both exact in real arithmetic:

* splat and slice are one CSR product each (the splat's density normalisation folded into the entries);
* a lattice convolution with few channels multiplies first and gathers after: ``Z = table @ [W_0 ... W_T]``
  on the source rows, then ``out[h] = sum_t Z[nb[h, t], t]``, one CSR product. It gathers ``C_out``
  instead of ``C_in`` floats per (vertex, tap) and its backward is another product, not a scatter.
  In the correlation, pc2's half is multiplied once per pc2 vertex instead of once per
  (pc1 vertex, displacement) that reaches it, 15x fewer multiply-adds at radius 1, and its taps are summed
  once per distinct displaced key h + o_i, ~4x fewer than once per (pc1 vertex, displacement).

Wide layers (``by_tap``) keep their per-tap matmuls over present neighbours only (those skip the
multiplies of absent taps, the bulk of the work there), with a gather whose backward is a CSR product.
"""

from __future__ import annotations

from typing import Optional

import torch
from torch import Tensor

from egoflow.layers.fast.operators import SparseOperator, as_dtype, cached, operator_dtype, point_operators, \
    sparse_times_dense, tap_operator
from egoflow.precision import matmul_dtype


def splat(features: Tensor, barycentric: Tensor, offsets: Tensor, num_vertices: int, normalize: bool,
          eps: float) -> Tensor:
    dtype = torch.promote_types(features.dtype, barycentric.dtype)
    plain, normalised = point_operators(barycentric, offsets, num_vertices, dtype, eps)
    return (normalised if normalize else plain).t(as_dtype(features, dtype))


def slice_features(table: Tensor, barycentric: Tensor, offsets: Tensor) -> Tensor:
    dtype = torch.promote_types(table.dtype, barycentric.dtype)
    plain, _ = point_operators(barycentric, offsets, table.shape[0], dtype, _SLICE_EPS)
    return plain @ as_dtype(table, dtype)


# The slice matrix does not depend on eps; one value shared with splat's default keeps one cache entry.
_SLICE_EPS = 1e-5


def tap_weights(weight: Tensor) -> Tensor:
    """``(T, C, C_out)`` -> ``(C, T·C_out)``: every tap's matrix side by side, column ``t·C_out + o``."""
    taps, channels, out_channels = weight.shape
    return weight.permute(1, 0, 2).reshape(channels, taps * out_channels)


def blur_multiply_first(table: Tensor, neighbors: Tensor, weight: Tensor, bias: Optional[Tensor]) -> Tensor:
    """``out[h] = bias + sum_t table[nb[h, t]] @ W_t`` as ``M @ (table @ [W_0 ... W_T])``."""
    taps, _, out_channels = weight.shape
    dtype = torch.promote_types(table.dtype, weight.dtype)
    per_tap = as_dtype(table, dtype) @ tap_weights(as_dtype(weight, dtype))
    per_tap = per_tap.reshape(table.shape[0] * taps, out_channels)
    out = tap_operator(neighbors, table.shape[0], dtype) @ per_tap
    return out if bias is None else out + bias


def _selection(index: Tensor, num_sources: int, dtype: torch.dtype) -> SparseOperator:
    """The ``(n, num_sources)`` matrix picking row ``index[i]`` for row i (every index present)."""
    dtype = operator_dtype(dtype)

    def build() -> SparseOperator:
        rows = torch.arange(index.numel(), device=index.device)
        ones = torch.ones(index.numel(), dtype=dtype, device=index.device)
        return SparseOperator.from_rows(rows, index, ones, (index.numel(), num_sources))
    return cached(index, ("select", num_sources, dtype), build)


class _Gather(torch.autograd.Function):
    """``table.index_select(0, index)`` whose backward sums rows by a cached CSR product."""

    @staticmethod
    def forward(ctx, table: Tensor, index: Tensor, op: SparseOperator) -> Tensor:
        ctx.op, ctx.dtype = op, table.dtype
        return table.index_select(0, index)

    @staticmethod
    def backward(ctx, grad: Tensor):
        return as_dtype(sparse_times_dense(ctx.op.transpose, grad), ctx.dtype), None, None


def blur_by_tap(table: Tensor, neighbors: Tensor, weight: Tensor, bias: Optional[Tensor]) -> Tensor:
    """The naive ``by_tap`` kernel (one matmul per tap over present neighbours) with a product backward."""
    num_vertices = neighbors.shape[0]
    dtype = torch.promote_types(table.dtype, weight.dtype)
    rows, source, counts = cached(neighbors, ("present by tap",), lambda: _present_by_tap(neighbors))
    product = matmul_dtype(table.device, dtype)  # under autocast: gather and multiply in the half type
    if table.dtype != product or weight.dtype != product:
        table, weight = table.to(product), weight.to(product)
    gathered = _Gather.apply(table, source, _selection(source, table.shape[0], table.dtype))
    out = table.new_zeros((num_vertices, weight.shape[2]), dtype=dtype)  # the taps summed in ``dtype``
    if bias is not None:
        out.add_(bias)
    for tap_rows, tap_rows_gathered, tap_weight, count in zip(
            rows.split(counts), gathered.split(counts), weight.unbind(0), counts):
        if count == num_vertices and product == dtype:
            out.addmm_(tap_rows_gathered, tap_weight)
        elif count == num_vertices:
            out.add_(tap_rows_gathered @ tap_weight)
        elif count > 0:
            out.index_add_(0, tap_rows, (tap_rows_gathered @ tap_weight).to(dtype))
    return out


def _present_by_tap(neighbors: Tensor) -> tuple[Tensor, Tensor, list[int]]:
    """Rows of every present (tap, vertex) pair tap-major, their source rows, and the count per tap."""
    taps, rows = (neighbors >= 0).T.nonzero(as_tuple=True)
    source = neighbors[rows, taps]
    return rows, source, torch.bincount(taps, minlength=neighbors.shape[1]).tolist()


def correlation_patch(table1: Tensor, feat2: Tensor, pc1_index: Tensor, displaced: Tensor, patches: Tensor,
                      weight: Tensor, bias: Tensor) -> Tensor:
    """The patch contraction of CorrBCL before its activations: ``(n, T_disp, width)``.

    ``y[h, i] = bias + sum_j T1[pc1[h, j]] @ W_j[:C1] + sum_j feat2[pc2[h, i, j]] @ W_j[C1:]`` with pc2's table
    factored (``LatticeScale.correlation_patches``): ``pc2[h, i] = patches[displaced[h, i]]``. pc2's sum is a
    multiply-first convolution over the distinct displaced keys, picked for each (h, i) after: the same
    terms in the same order as over the whole table, on ~4x fewer entries. pc1's is one per vertex.
    """
    n, displacement_taps = displaced.shape
    own = table1.shape[1]
    first = blur_multiply_first(table1, pc1_index, weight[:, :own], bias)
    per_key = blur_multiply_first(feat2, patches, weight[:, own:], None)
    index = displaced.reshape(-1)
    second = _Gather.apply(per_key, index, _selection(index, per_key.shape[0], per_key.dtype))
    return second.view(n, displacement_taps, -1) + first[:, None]
