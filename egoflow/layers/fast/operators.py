"""Constant sparse matrices applied to dense tables, with the transpose as their backward.

Every lattice op is a linear map whose structure is fixed by the lattice: splat and slice mix
``d+1`` rows per point, a lattice convolution (after its per-tap multiply) sums one row per present
neighbour. As a CSR matrix the forward is one sparse-dense product, and the backward is a product
with the transposed matrix, another CSR built once: no scatter (``index_add``) anywhere, which on
the CPU was 3-10x slower than the product for the same rows. The matrices are built once per
lattice table and cached on the table tensor, so every layer on that lattice, and the forward and
the backward, reuse them. Plain PyTorch (CSR products run on the CPU and on CUDA).
"""

from __future__ import annotations

import warnings
import weakref
from typing import Callable, Optional, TypeVar, Union

import numpy as np
import torch
from torch import Tensor

from egoflow.layers.fast.loops import bounded_transpose_rows, column_order, point_tables, tap_columns
from egoflow.precision import float32_region

_CACHE_ATTRIBUTE = "_egoflow_sparse_operators"
_INT32_LIMIT = 2**31 - 1
T = TypeVar("T")
_NUMPY_INDEX = {torch.int32: np.int32, torch.int64: np.int64}
_NUMPY_FLOAT = {torch.float32: np.float32, torch.float64: np.float64}  # the compiled loops' float types


def _compiled(table: Tensor, dtype: torch.dtype) -> bool:
    """Whether the compiled loops (``egoflow.layers.fast.loops``) build this table's matrices: CPU
    tables of their float types; every other goes through tensor ops."""
    return table.device.type == "cpu" and dtype in _NUMPY_FLOAT


def operator_dtype(dtype: torch.dtype) -> torch.dtype:
    """The type of the lattice matrices applied to tables of ``dtype``: float32 for the half types (the CPU
    has no half-type CSR product; one rule on every device, docs/DESIGN.md "Mixed precision")."""
    return torch.float32 if dtype in (torch.bfloat16, torch.float16) else dtype


def as_dtype(x: Tensor, dtype: torch.dtype) -> Tensor:
    """``x.to(dtype)`` without the call where ``x`` has it already: a no-op ``.to()`` is still an ATen call,
    and the lattice ops make thousands a step."""
    return x if x.dtype == dtype else x.to(dtype)


def _index_dtype(size: int) -> torch.dtype:
    return torch.int32 if size <= _INT32_LIMIT else torch.int64


def _csr(crow: Tensor, col: Tensor, values: Tensor, shape: tuple[int, int]) -> Tensor:
    # int32 indices where they fit: the CPU's CSR product is 1.4-1.7x faster with them on the lattice's
    # narrow tables (and cuSPARSE's native index type); built once per matrix, reused by every product.
    index = _index_dtype(max(col.numel(), *shape))
    crow, col = as_dtype(crow, index), as_dtype(col, index)
    with warnings.catch_warnings():  # "CSR support is in beta": we rely only on csr @ dense
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(crow, col, values, size=shape, check_invariants=False)


def _row_pointers(counts: Tensor) -> Tensor:
    return torch.cat([counts.new_zeros(1), torch.cumsum(counts, 0)])


def _stable_order(keys: Tensor, bound: int) -> Tensor:
    """Permutation sorting int64 ``keys`` (all in [0, bound)) stably."""
    n = keys.numel()
    if keys.device.type == "cpu" and bound * max(n, 1) < 2**63:
        # key·n + position is unique, so an unstable sort of it is the stable sort of the keys;
        # numpy's int64 sort is far faster than torch's stable sort on the CPU.
        composite = np.sort(keys.numpy() * n + np.arange(n, dtype=np.int64))
        return torch.from_numpy(composite % n)
    return torch.sort(keys, stable=True).indices


def _present_by_column(cols: Tensor, present: Tensor, bound: int) -> tuple[Tensor, Tensor]:
    """Flat positions of the present entries in stable column order, and their columns (all < ``bound``)."""
    if cols.device.type == "cpu":
        # numpy's masking, fancy indexing and int64 sort are ~2x faster than torch's here, single-threaded.
        flat, mask = cols.numpy().reshape(-1), present.numpy().reshape(-1)
        kept = np.flatnonzero(mask)
        n = kept.size
        if bound * max(n, 1) < 2**63:
            composite = np.sort(flat[kept] * n + np.arange(n, dtype=np.int64))
            return torch.from_numpy(kept[composite % n]), torch.from_numpy(composite // n)
    kept = present.reshape(-1).nonzero().squeeze(1)
    column = cols.reshape(-1).take(kept)
    order = torch.sort(column, stable=True)
    return kept.take(order.indices), order.values


def _fixed_width(cols: Tensor, values: Tensor, num_cols: int) -> Tensor:
    """CSR of an ``(n, k)`` table of columns and entries, k per row (absent entries: value 0)."""
    n, k = cols.shape
    index = _index_dtype(max(n * k, num_cols))
    crow = torch.arange(0, n * k + 1, k, dtype=index, device=cols.device) if k else cols.new_zeros(n + 1)
    return _csr(crow, cols.reshape(-1), values.reshape(-1), (n, num_cols))


class SparseOperator:
    """A constant matrix ``M`` (CSR): ``M @ x`` and ``M.t(x)`` (= ``M^T @ x``), each differentiable with
    the other as its backward. ``transpose``: ``M^T`` as CSR, or how to build it on first use (an
    evaluation of ``M @ x`` never needs it)."""

    def __init__(self, matrix: Tensor, transpose: Union[Tensor, Callable[[], Tensor]]):
        self.matrix = matrix
        self.shape = tuple(matrix.shape)
        self._transpose = transpose

    @classmethod
    def from_rows(cls, rows: Tensor, cols: Tensor, values: Tensor, shape: tuple[int, int],
                  order: Optional[Tensor] = None) -> SparseOperator:
        """Entries in row-major order (``rows`` sorted); the transpose by a stable sort of the columns (on the
        CPU a compiled counting sort), or by ``order``, that sort given."""
        counts = torch.bincount(rows, minlength=shape[0]) if rows.numel() else rows.new_zeros(shape[0])
        matrix = _csr(_row_pointers(counts), cols, values, shape)

        def transpose() -> Tensor:
            if order is None and _compiled(cols, values.dtype):
                crow_t, by_col = (torch.from_numpy(a) for a in column_order(
                    cols.contiguous().numpy(), shape[1], _NUMPY_INDEX[_index_dtype(max(cols.numel(), *shape))]))
                return _csr(crow_t, rows.take(by_col), values.take(by_col), (shape[1], shape[0]))
            by_col = _stable_order(cols, shape[1]) if order is None else order
            col_counts = torch.bincount(cols, minlength=shape[1]) if cols.numel() else cols.new_zeros(shape[1])
            return _csr(_row_pointers(col_counts), rows[by_col], values[by_col], (shape[1], shape[0]))
        return cls(matrix, transpose)

    @property
    def transpose(self) -> Tensor:
        if callable(self._transpose):
            self._transpose = self._transpose()
        return self._transpose

    def __matmul__(self, x: Tensor) -> Tensor:
        return _Product.apply(x, self, False)

    def t(self, x: Tensor) -> Tensor:
        """``M^T @ x``."""
        return _Product.apply(x, self, True)


def sparse_times_dense(matrix: Tensor, dense: Tensor) -> Tensor:
    """``matrix @ dense`` for a CSR ``matrix``, written straight into a fresh table: the CPU's ``@`` fills a
    table of zeros, multiplies into another and copies it over, and an out-of-place ``addmm`` still copies
    its input table into the result; the CPU's in-place ``addmm_`` with ``beta=0`` makes one pass and
    ignores what the uninitialised table held, NaNs included (tested). Other devices get zeros, which cost
    them one cheap pass, and the out-of-place call. The product runs in the matrix's type, outside autocast
    (a table of a half type is cast to it first): the result has the matrix's type."""
    dense = as_dtype(dense, matrix.dtype).contiguous()
    shape = (matrix.shape[0], dense.shape[1])
    if dense.device.type == "cpu":
        return dense.new_empty(shape).addmm_(matrix, dense, beta=0)
    with float32_region(dense.device):  # autocast would cast the CSR matrix to the half type
        return torch.addmm(dense.new_zeros(shape), matrix, dense, beta=0)


class _Product(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor, op: SparseOperator, transposed: bool) -> Tensor:
        ctx.op, ctx.transposed, ctx.dtype = op, transposed, x.dtype
        return sparse_times_dense(op.transpose if transposed else op.matrix, x)

    @staticmethod
    def backward(ctx, grad: Tensor):
        if not ctx.needs_input_grad[0]:
            return None, None, None
        op = ctx.op
        return as_dtype(sparse_times_dense(op.matrix if ctx.transposed else op.transpose, grad), ctx.dtype), None, None


def cached(owner: Tensor, key: tuple, build: Callable[[], T], depends_on: Optional[Tensor] = None) -> T:
    """``build()`` once per ``owner`` tensor (and ``key``), rebuilt if ``owner`` or ``depends_on`` changed.

    Stored on the tensor object itself, so an operator lives exactly as long as its lattice table.
    A table changed in place (its ``_version`` moves) or another ``depends_on`` tensor gets a new one.
    """
    store = owner.__dict__.setdefault(_CACHE_ATTRIBUTE, {})
    stamp = (_version(owner),) if depends_on is None else (_version(owner), _version(depends_on))
    entry = store.get(key)
    if entry is not None:
        op, saved_stamp, ref = entry
        if saved_stamp == stamp and (ref is None or ref() is depends_on):
            return op
    op = build()
    store[key] = (op, stamp, None if depends_on is None else weakref.ref(depends_on))
    return op


def _version(tensor: Tensor) -> int:
    # Inference tensors (made under torch.inference_mode) have no version counter; they cannot be
    # changed in place outside inference mode, and the lattice code never changes its tables.
    return -1 if tensor.is_inference() else tensor._version


def _point_operators_compiled(offsets: Tensor, weights: Tensor, num_vertices: int, eps: float
                              ) -> tuple[SparseOperator, SparseOperator]:
    """:func:`point_operators` of a CPU cloud, the normalisation and both transposes by one compiled pass."""
    points, corners = offsets.shape
    shape = (points, num_vertices)
    index = _index_dtype(max(weights.numel(), *shape))
    normalised, crow_t, rows_t, weights_t, normalised_t = (torch.from_numpy(a) for a in point_tables(
        offsets.contiguous().numpy(), weights.contiguous().numpy(), num_vertices, eps, _NUMPY_INDEX[index]))
    cols = offsets.reshape(-1)
    return tuple(SparseOperator(_fixed_width(cols.view(points, corners), entries.view(points, corners), num_vertices),
                                _csr(crow_t, rows_t, transposed, (num_vertices, points)))
                 for entries, transposed in ((weights, weights_t), (normalised, normalised_t)))


def tap_operator(neighbors: Tensor, num_sources: int, dtype: torch.dtype) -> SparseOperator:
    """``(n, T)`` neighbour table -> the ``(n, num_sources·T)`` matrix with ``(M @ Z)[h] = sum_t Z[nb[h,t]·T + t]``.

    ``Z`` is a table already multiplied by each tap's weight (``(num_sources·T, C)``, row ``s·T + t``),
    so ``M @ Z`` is the lattice convolution. T entries per row, absent neighbours (-1) as zeros: no
    masking to build it.

    The transpose has a row per (source, tap). A lattice table finds each neighbour by its key, so
    source ``s`` is tap ``t`` of at most one row (the vertex, or the correlation's displaced key, at
    ``key(s) - o_t``): a row with at most one entry. Such a transpose is a fixed-width table filled by
    one scatter, without a sort; a table that breaks the bound (random test tables) gets its transpose
    from a stable sort of the columns instead.
    """
    dtype = operator_dtype(dtype)

    def build() -> SparseOperator:
        taps = neighbors.shape[1]
        index = _index_dtype(max(neighbors.numel(), num_sources * taps))
        if _compiled(neighbors, dtype):
            cols, values = (torch.from_numpy(a) for a in tap_columns(
                neighbors.contiguous().numpy(), _NUMPY_INDEX[index], _NUMPY_FLOAT[dtype]))
        else:
            cols, values = _tap_columns_by_ops(neighbors, index, dtype)
        matrix = _fixed_width(cols, values, num_sources * taps)

        def transpose() -> Tensor:  # only a backward needs it
            bounded = _bounded_transpose(neighbors, num_sources, values)
            if bounded is not None:
                return bounded
            position, column = _present_by_column(cols.long(), neighbors >= 0, num_sources * taps)
            col_counts = torch.bincount(column, minlength=num_sources * taps)
            ones = torch.ones(position.numel(), dtype=dtype, device=position.device)
            return _csr(_row_pointers(col_counts), torch.div(position, taps, rounding_mode="floor"), ones,
                        (num_sources * taps, neighbors.shape[0]))
        return SparseOperator(matrix, transpose)
    return cached(neighbors, ("taps", num_sources, dtype), build)


def _tap_columns_by_ops(neighbors: Tensor, index: torch.dtype, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """The tap matrix's columns ``max(nb, 0)·T + t`` and 0/1 entries in tensor ops (any device)."""
    # In place: these tables are large and memory-bound, every fresh temporary costs a pass.
    tap = torch.arange(neighbors.shape[1], dtype=index, device=neighbors.device)
    cols = neighbors.to(index).clamp_min_(0).mul_(neighbors.shape[1]).add_(tap)
    # Through uint8: torch's bool -> float conversion is not vectorised on the CPU (~20x slower).
    return cols, (neighbors >= 0).view(torch.uint8).to(dtype)


def _bounded_transpose(neighbors: Tensor, num_sources: int, values: Tensor) -> Optional[Tensor]:
    """The transpose of :func:`tap_operator`'s matrix (``values``: its entries, 1 present, 0 absent) as a
    table of one entry per row, if no (source, tap) is reached twice; else None. A CPU table is scattered
    by a compiled loop, any other by :func:`_bounded_transpose_by_ops`: the same table."""
    if not _compiled(neighbors, values.dtype):
        return _bounded_transpose_by_ops(neighbors, num_sources, values)
    index = _index_dtype(max(num_sources * neighbors.shape[1], neighbors.shape[0]))  # _fixed_width's
    scattered = bounded_transpose_rows(neighbors.contiguous().numpy(), num_sources, _NUMPY_INDEX[index],
                                       _NUMPY_FLOAT[values.dtype])
    if scattered is None:
        return None
    rows, filled = (torch.from_numpy(a) for a in scattered)
    return _fixed_width(rows.view(-1, 1), filled.view(-1, 1), neighbors.shape[0])


def _bounded_transpose_by_ops(neighbors: Tensor, num_sources: int, values: Tensor) -> Optional[Tensor]:
    """:func:`_bounded_transpose` in tensor ops (any device).

    Entry (row r, tap t) of source s goes to slot ``s·T + t``, shifted by ``T`` so that the absent entries
    (s = -1) land in slots of their own, dropped after. One scatter of the rows into slots marked empty:
    two entries in one slot leave fewer filled slots than present entries, which breaks the bound
    (cheaper than a scatter-add counting the hits per slot).
    """
    n, taps = neighbors.shape
    device = neighbors.device
    slot = torch.add(torch.arange(taps, device=device).add_(taps), neighbors, alpha=taps).view(-1)  # one pass
    size = (num_sources + 1) * taps
    entry_rows = _entry_rows(n, taps, device)
    rows = torch.full((size,), -1, dtype=entry_rows.dtype, device=device).scatter_(0, slot, entry_rows)[taps:]
    filled = (rows >= 0).view(torch.uint8).to(values.dtype)
    # Sums of 0/1 are exact counts in float64, and in float32 below 2^24 entries (5x cheaper than
    # a float64 sum of float32); one host sync per table and backward.
    small = values.dtype == torch.float32 and values.numel() < 2**24
    exact = torch.float32 if small else torch.float64
    if bool(filled.sum(dtype=exact) != values.sum(dtype=exact)):
        return None
    return _fixed_width(rows.clamp_min_(0).view(-1, 1), filled.view(-1, 1), n)


_ENTRY_ROWS: dict[tuple[int, torch.device], Tensor] = {}
_ENTRY_ROWS_LIMIT = 1 << 22  # entries kept per (k, device): 16 MiB of int32


def _entry_rows(n: int, k: int, device: torch.device) -> Tensor:
    """``arange(n).repeat_interleave(k)``: the row of each entry of an (n, k) table, sliced from a buffer
    kept for the next table of k columns (every lattice step builds dozens of them). int32 where the
    rows fit (the CSR index type)."""
    if n * k > _ENTRY_ROWS_LIMIT:
        return torch.arange(n, dtype=_index_dtype(n * k), device=device).repeat_interleave(k)
    kept = _ENTRY_ROWS.get((k, device))
    if kept is None or kept.numel() < n * k:
        kept = torch.arange(min(2 * n, _ENTRY_ROWS_LIMIT // k), dtype=torch.int32, device=device).repeat_interleave(k)
        _ENTRY_ROWS[(k, device)] = kept
    return kept[: n * k]


def point_operators(barycentric: Tensor, offsets: Tensor, num_vertices: int, dtype: torch.dtype,
                    eps: float) -> tuple[SparseOperator, SparseOperator]:
    """The ``(P, H)`` slice matrix ``L[p, offsets[p, k]] = barycentric[p, k]`` of a cloud, and the same
    matrix with each entry divided by its vertex's ``(sum of weights + eps)``: the density-normalised
    splat is that one transposed (``.t(features)``), the plain splat ``L.t(features)``."""
    dtype = operator_dtype(dtype)

    def build() -> tuple[SparseOperator, SparseOperator]:
        points, corners = offsets.shape
        weights = barycentric.detach().to(dtype).reshape(-1)
        if _compiled(offsets, dtype):
            return _point_operators_compiled(offsets, weights, num_vertices, eps)
        return _point_operators_by_ops(offsets, weights, num_vertices, eps)
    return cached(offsets, ("points", num_vertices, dtype, eps), build, depends_on=barycentric)


def _point_operators_by_ops(offsets: Tensor, weights: Tensor, num_vertices: int, eps: float
                            ) -> tuple[SparseOperator, SparseOperator]:
    """:func:`point_operators` in tensor ops (any device)."""
    points, corners = offsets.shape
    rows = _entry_rows(points, corners, offsets.device)
    cols = offsets.reshape(-1)
    order = _stable_order(cols, num_vertices)  # both matrices' transposes: built by the splat anyway
    density = torch.zeros(num_vertices, dtype=weights.dtype, device=offsets.device).index_add_(0, cols, weights)
    normalised = weights / (density + eps)[cols]
    return (SparseOperator.from_rows(rows, cols, weights, (points, num_vertices), order),
            SparseOperator.from_rows(rows, cols, normalised, (points, num_vertices), order))
