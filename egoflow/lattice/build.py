"""Build the whole lattice pyramid of a batch of cloud pairs on the input's device.

Each cloud is hashed on its own per scale, by one sort (``tables="sorted"``, any device) or by the
compiled hash table of ``egoflow.lattice.hashing`` (``"hashed"``, the CPU's default): the packed key's
top digit is the sample, so each sample keeps its own table within the batch. Vertices are
numbered in order of first occurrence (scanning points, then the d+1 vertices of
each point), the reference's hash order, samples in batch order: the concatenated
batch layout of ``egoflow.lattice.types``. pc1's correlation queries are then looked
up in pc2's table (:func:`join_lattices`), so a cloud that does not move (pc2 over
the K refinement steps) is hashed once and joined to each rebuilt pc1.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np
import torch
from torch import Tensor

from egoflow.lattice import hashing
from egoflow.lattice.offsets import neighbor_offsets
from egoflow.lattice.packing import KeyPacker, LatticeRangeError
from egoflow.lattice.scales import PAPER_SCALES, ScaleSpec, ScaleTable
from egoflow.lattice.simplex import (
    elevate,
    enclosing_simplex,
    exact_next_elevated,
    reference_next_points,
)
from egoflow.lattice.types import CloudLattice, LatticePyramid, LatticeScale
from egoflow.precision import float32_region

MODES = ("exact", "reference")
# How keys are numbered and looked up: "hashed" by a compiled hash table (CPU tensors only), "sorted" by a
# sort and binary searches (any device; the plain path, and the one the hashed tables are tested against).
# "auto": hashed on the CPU, sorted elsewhere. Both give the same lattice.
TABLES = ("auto", "hashed", "sorted")
# Default "exact": coarse scales come from integer keys, (f'/f)·key, so every device
# and every batch composition gives the same lattice, without the reference's float
# noise (exact ties and "phantom" vertices of total weight < 1e-4, docs/LATTICE_NOTES.md).
# Scale 0 is identical in both modes. Use "reference" to reproduce the published
# code's coarse lattices (golden vectors, checkpoints trained on them).
DEFAULT_MODE = "exact"

Cloud = Union[Tensor, Sequence[Tensor]]


def _flatten(cloud: Cloud, name: str) -> tuple[Tensor, Tensor, list[int]]:
    """(B, N, d) tensor or list of (N_b, d) -> (P, d) concatenated points, (P,) sample ids, sizes."""
    if isinstance(cloud, Tensor):
        if cloud.dim() != 3 or cloud.shape[0] == 0:
            raise ValueError(f"{name} must be (B, N, d) or a list of (N_b, d) tensors, got shape {tuple(cloud.shape)}")
        sizes = [cloud.shape[1]] * cloud.shape[0]
        points = cloud.reshape(-1, cloud.shape[2])
    else:
        parts = list(cloud)
        if not parts or not all(isinstance(p, Tensor) and p.dim() == 2 for p in parts):
            raise ValueError(f"{name} must be (B, N, d) or a non-empty list of (N_b, d) tensors")
        sizes = [p.shape[0] for p in parts]
        points = torch.cat(parts) if len(parts) > 1 else parts[0]
    if min(sizes) == 0:
        raise ValueError(f"{name}: sample {sizes.index(0)} has no points")
    batch = torch.repeat_interleave(
        torch.arange(len(sizes), device=points.device), torch.tensor(sizes, device=points.device)
    )
    return points, batch, sizes


_MISS_KEY = torch.iinfo(torch.int64).max  # above every packed key (they stay below 2^62)


class _VertexTable:
    """The sorted packed keys of one scale and the maps between sorted slots and vertex ids.

    A stable sort makes the first entry of each run of equal keys its first occurrence,
    which numbers the vertices in the reference's hash order. Slot ``U`` means "absent".
    """

    def __init__(self, packed: Tensor, key_bound: int):
        """``packed``: (E,) int64 keys of the simplex entries, all in [0, key_bound)."""
        device = packed.device
        num_entries = packed.numel()
        entries = torch.arange(num_entries, device=device)
        if key_bound * num_entries < 2**63:
            # key·E + entry is unique, so an unstable sort of it is the stable sort of the keys;
            # sorting values alone is ~10x faster than torch's stable sort on the CPU.
            composite = _sort_values(packed * num_entries + entries)
            values, perm = composite // num_entries, composite % num_entries
        else:
            values, perm = torch.sort(packed, stable=True)
        starts = torch.ones_like(values, dtype=torch.bool)
        starts[1:] = values[1:] != values[:-1]
        self.sorted_keys = values[starts]
        self.num = self.sorted_keys.numel()
        first = perm[starts]
        self.entry_slot = torch.empty_like(perm)
        self.entry_slot[perm] = torch.cumsum(starts, 0) - 1
        # First occurrences are distinct entries: order them by a counting sort over the entries.
        slot_at_entry = torch.full((num_entries,), -1, dtype=torch.int64, device=device)
        slot_at_entry[first] = torch.arange(self.num, device=device)
        self.id_to_slot = slot_at_entry[slot_at_entry >= 0]
        self.first_entry = first.take(self.id_to_slot)
        self._search_keys = torch.cat([self.sorted_keys, torch.tensor([_MISS_KEY], device=device)])
        # Slot -> vertex id, -1 for slot U.
        self.slot_to_id = torch.empty(self.num + 1, dtype=torch.int64, device=device)
        self.slot_to_id[self.id_to_slot] = torch.arange(self.num, device=device)
        self.slot_to_id[-1] = -1

    def find(self, queries: Tensor) -> Tensor:
        """Slot of each packed query, U where the key is not in the lattice.

        Callers lay queries out so that each row is sorted (one row per offset): on the
        CPU, numpy's binary search then starts from the previous answer, ~4x faster than
        torch.searchsorted on the same input (identical results: leftmost insertion point).
        """
        slot = sorted_search(self._search_keys, queries)
        return slot.masked_fill_(self._search_keys.take(slot) != queries, self.num)


def lattice_dtype(dtype: torch.dtype) -> torch.dtype:
    """The float type a lattice is built in for points of ``dtype``: float64 stays, anything else is float32."""
    return torch.float64 if dtype == torch.float64 else torch.float32


def _sort_values(values: Tensor) -> Tensor:
    if values.device.type == "cpu":
        return torch.from_numpy(np.sort(values.numpy()))  # numpy's int64 sort is far faster on the CPU
    return torch.sort(values).values


def sorted_search(sorted_keys: Tensor, queries: Tensor, backend: Optional[str] = None) -> Tensor:
    """Leftmost insertion points of int64 ``queries`` in ``sorted_keys``: numpy on the CPU, torch elsewhere."""
    backend = backend or ("numpy" if queries.device.type == "cpu" else "torch")
    if backend == "numpy":
        return torch.from_numpy(np.searchsorted(sorted_keys.numpy(), queries.contiguous().numpy()))
    return torch.searchsorted(sorted_keys, queries)


@functools.lru_cache(maxsize=None)
def _half_taps(radius: int, d: int) -> tuple[Tensor, list[int], list[int]]:
    """The offsets, one tap of each ± pair (the one searched) and the tap of its negation."""
    offsets = neighbor_offsets(radius, d)
    matches = (offsets.unsqueeze(1) == -offsets.unsqueeze(0)).all(-1)  # [j, j']: o_j = -o_j'
    negation = matches.float().argmax(1).tolist()
    searched = [j for j in range(1, offsets.shape[0]) if j < negation[j]]
    return offsets, searched, [negation[j] for j in searched]


@functools.lru_cache(maxsize=None)
def _pair_sums(displacement_radius: int, patch_radius: int, d: int) -> tuple[Tensor, Tensor, int, int]:
    """The distinct sums o_i + o_j of displacement and patch taps, and which sum each (i, j) is."""
    displacement = neighbor_offsets(displacement_radius, d)
    patch = neighbor_offsets(patch_radius, d)
    combined = (displacement.unsqueeze(1) + patch.unsqueeze(0)).reshape(-1, d + 1)
    distinct, which = torch.unique(combined, dim=0, return_inverse=True)
    return distinct, which, displacement.shape[0], patch.shape[0]


def _neighbor_slots(table: _VertexTable, radius: int, d: int, packer: KeyPacker, count: int) -> Tensor:
    """(T, U+1) slot of (vertex + offset_j) for the vertices of sorted slots [0, count); row 0 = the vertex.

    Offsets come in ± pairs, and a + o = b exactly when b - o = a, so only one of each
    pair is searched and its hits are scattered into the opposite tap. Tap-major, with
    queries in sorted-key order (fast searches, contiguous rows); column U absorbs misses.
    """
    offsets, searched, mirrored = _half_taps(radius, d)
    keys = table.sorted_keys[:count]
    device = keys.device
    width = table.num + 1
    result = torch.full((offsets.shape[0], width), table.num, dtype=torch.int64, device=device)
    own = torch.arange(count, device=device)
    result[0, :count] = own
    if searched:
        found = table.find(packer.pack_offsets(offsets[searched]).unsqueeze(1) + keys.unsqueeze(0))  # (T/2, count)
        result[torch.tensor(searched, device=device), :count] = found
        # A hit b of tap j from a means tap -j of b is a; misses land in the spare column.
        target = found + width * torch.tensor(mirrored, device=device).unsqueeze(1)
        result.view(-1).index_put_((target.reshape(-1),), own.expand_as(found).reshape(-1))
    return result


def _by_id(table: _VertexTable, slots: Tensor, count: int, values: Optional[_VertexTable] = None) -> Tensor:
    """A tap-major (T, >= count) table of ``values``' slots (default: ``table``'s) for ``table``'s sorted
    slots [0, count) -> (count, T) vertex ids of ``values``, rows in ``table``'s id order."""
    # gather with an expanded index picks the same columns as index_select(1, ...), 3-8x faster on the CPU.
    columns = slots.gather(1, table.id_to_slot[:count].expand(slots.shape[0], -1))
    return (values or table).slot_to_id.take(columns).t().contiguous()


@dataclass
class CloudPyramid:
    """One cloud of a batch at each scale built, with the hash tables that :func:`join_lattices` needs."""

    clouds: list[CloudLattice]
    tables: list[_VertexTable]
    packers: list[KeyPacker]
    specs: tuple[ScaleSpec, ...]
    batch_size: int

    def __len__(self) -> int:
        return len(self.clouds)


def _build_scale(elevated: Tensor, point_batch: Tensor, batch_size: int, spec: ScaleSpec, hashed: bool
                 ) -> tuple[CloudLattice, Union[_VertexTable, hashing.KeyTable], KeyPacker]:
    """One scale of one cloud of the batch: its lattice, hash table and key packer."""
    d1 = elevated.shape[1]
    d = d1 - 1
    _check_resolution(elevated, spec)
    if hashed:
        return _hashed_scale(elevated, point_batch, batch_size, spec)
    simplex = enclosing_simplex(elevated)
    packer = KeyPacker.for_simplices(simplex.remainder0, simplex.rank, d * spec.max_offset_steps, batch_size)
    packed = packer.pack_simplices(simplex.remainder0, simplex.rank, point_batch)  # [vertex k, point p]
    # Entries in point-major order (entry p·(d+1) + k), the reference's insertion order.
    table = _VertexTable(packed.t().reshape(-1), packer.group_stride * batch_size)

    first_point = torch.div(table.first_entry, d1, rounding_mode="floor")
    vertex_keys = simplex.vertex_keys_of(first_point, table.first_entry % d1)
    vertex_batch = torch.div(table.sorted_keys[table.id_to_slot], packer.group_stride, rounding_mode="floor")
    cloud = CloudLattice(
        barycentric=simplex.barycentric, offsets=table.slot_to_id.take(table.entry_slot).view(-1, d1),
        el_minus_gr=simplex.el_minus_gr,
        blur_neighbors=_by_id(table, _neighbor_slots(table, spec.blur_radius, d, packer, table.num), table.num),
        keys=vertex_keys, point_batch=point_batch, vertex_batch=vertex_batch,
        vertex_counts=torch.bincount(vertex_batch, minlength=batch_size),
    )
    return cloud, table, packer


def _hashed_scale(elevated: Tensor, point_batch: Tensor, batch_size: int, spec: ScaleSpec
                  ) -> tuple[CloudLattice, hashing.KeyTable, KeyPacker]:
    """:func:`_build_scale` by compiled loops and a hash table (CPU): the same lattice, the integer work of
    the simplices in one pass each, each neighbour found by its own query."""
    d1 = elevated.shape[1]
    simplex = enclosing_simplex(elevated, ranks=hashing.simplex_ranks)
    lo, hi = hashing.vertex_range(simplex.remainder0, simplex.rank)
    packer = KeyPacker(lo, hi, (d1 - 1) * spec.max_offset_steps, batch_size)
    table = hashing.KeyTable(hashing.pack_entries(simplex.remainder0, simplex.rank, point_batch,
                                                  packer.digit_base, packer.digit_strides, packer.group_stride))
    vertex_batch = torch.div(table.keys, packer.group_stride, rounding_mode="floor")
    cloud = CloudLattice(
        barycentric=simplex.barycentric, offsets=table.entry_id.view(-1, d1), el_minus_gr=simplex.el_minus_gr,
        blur_neighbors=_hashed_neighbors(table, spec.blur_radius, d1 - 1, packer),
        keys=hashing.entry_keys(simplex.remainder0, simplex.rank, table.first_entry), point_batch=point_batch,
        vertex_batch=vertex_batch, vertex_counts=torch.bincount(vertex_batch, minlength=batch_size),
    )
    return cloud, table, packer


def _hashed_neighbors(table: hashing.KeyTable, radius: int, d: int, packer: KeyPacker) -> Tensor:
    """(H, T) vertex id of (vertex + offset_j), -1 where absent; column 0 = the vertex."""
    return table.neighbors(packer.pack_offsets(neighbor_offsets(radius, d)), *_tap_pairs(radius, d))


@functools.lru_cache(maxsize=None)
def _tap_pairs(radius: int, d: int) -> tuple[Tensor, Tensor]:
    _, searched, mirrored = _half_taps(radius, d)
    return torch.tensor(searched, dtype=torch.int64), torch.tensor(mirrored, dtype=torch.int64)


def build_cloud_lattice(cloud: Cloud, scales: ScaleTable = PAPER_SCALES, *, mode: str = DEFAULT_MODE,
                        num_scales: Optional[int] = None, position_gradient: bool = False,
                        dtype: Optional[torch.dtype] = None, name: str = "cloud", tables: str = "auto"
                        ) -> CloudPyramid:
    """One cloud of a batch at every scale (or the first ``num_scales``), for :func:`join_lattices`.

    ``cloud``: (B, N, d) or a list of (N_b, d); ``dtype``: the lattice's float type (default float64 for
    float64 input, float32 otherwise). ``mode``, ``position_gradient`` and ``tables``: as in
    :func:`build_lattice`.
    """
    if mode not in MODES:
        raise ValueError(f"unknown lattice mode {mode!r}; choose from {', '.join(MODES)}")
    if tables not in TABLES:
        raise ValueError(f"unknown lattice tables {tables!r}; choose from {', '.join(TABLES)}")
    specs = scales.specs if num_scales is None else scales.specs[:num_scales]
    if not specs:
        raise ValueError(f"num_scales must be >= 1, got {num_scales}")
    points, batch, sizes = _flatten(cloud, name)
    with float32_region(points.device):  # positions, weights and keys never in a half type
        return _build_cloud_lattice(points, batch, len(sizes), specs, mode, position_gradient, dtype, name, tables)


def _build_cloud_lattice(points: Tensor, batch: Tensor, batch_size: int, specs: Sequence[ScaleSpec], mode: str,
                         position_gradient: bool, dtype: Optional[torch.dtype], name: str, tables: str
                         ) -> CloudPyramid:
    hashed = tables == "hashed" or (tables == "auto" and points.device.type == "cpu")
    if hashed and points.device.type != "cpu":
        raise ValueError(f"hashed lattice tables are built on the CPU only, {name} is on {points.device}")
    dtype = dtype or lattice_dtype(points.dtype)
    points = points.to(dtype)
    if not position_gradient:
        points = points.detach()
    _check_finite(points)

    spec_factor = specs[0].scale_factor
    scaled = points * spec_factor if dtype == torch.float64 else (points.double() * _f32(spec_factor)).float()
    elevated = elevate(scaled)
    clouds, tables, packers = [], [], []
    for s, spec in enumerate(specs):
        lattice, table, packer = _build_scale(elevated, batch, batch_size, spec, hashed)
        clouds.append(lattice)
        tables.append(table)
        packers.append(packer)
        if s + 1 < len(specs):
            f_next = specs[s + 1].scale_factor
            if mode == "exact":
                elevated = exact_next_elevated(lattice.keys, spec_factor, f_next, dtype)
            else:
                elevated = elevate(reference_next_points(lattice.keys, spec_factor, f_next, dtype))
            spec_factor = f_next
            batch = lattice.vertex_batch
    return CloudPyramid(clouds, tables, packers, tuple(specs), batch_size)


def join_lattices(pc1: CloudPyramid, pc2: CloudPyramid, num_scales: Optional[int] = None) -> LatticePyramid:
    """The pyramid of (pc1, pc2): both clouds' lattices and, where a scale has one, its correlation tables.

    Both must come from the same scale table on the same device, with the same batch size; the pyramid has
    the scales both have (or the first ``num_scales``).
    """
    count = min(len(pc1), len(pc2)) if num_scales is None else num_scales
    if count < 1 or count > min(len(pc1), len(pc2)):
        raise ValueError(f"cannot join {count} scales of clouds built with {len(pc1)} and {len(pc2)}")
    if pc1.specs[:count] != pc2.specs[:count]:
        raise ValueError("pc1 and pc2 were built with different scale tables")
    if pc1.batch_size != pc2.batch_size:
        raise ValueError(f"pc1 has {pc1.batch_size} samples but pc2 has {pc2.batch_size}")
    if type(pc1.tables[0]) is not type(pc2.tables[0]):
        raise ValueError("pc1 and pc2 were built with different lattice tables (hashed and sorted)")
    keys1, keys2 = pc1.clouds[0].keys, pc2.clouds[0].keys
    if keys1.shape[1] != keys2.shape[1] or keys1.device != keys2.device:
        raise ValueError("pc1 and pc2 must have the same number of coordinates and the same device")
    out = []
    for s, spec in enumerate(pc1.specs[:count]):
        tables = {}
        if spec.has_correlation and isinstance(pc1.tables[s], hashing.KeyTable):
            names = ("corr_pc1", "corr_displaced", "corr_patches")
            tables = dict(zip(names, _hashed_correlation_tables(pc1, pc2, s)))
        elif spec.has_correlation:
            tables = dict(zip(("corr_pc1", "corr_pc2"), _correlation_tables(pc1, pc2, s)))
        out.append(LatticeScale(spec.scale_factor, pc1.clouds[s], pc2.clouds[s], **tables))
    return LatticePyramid(scales=out, batch_size=pc1.batch_size)


def _correlation_tables(pc1: CloudPyramid, pc2: CloudPyramid, s: int) -> tuple[Tensor, Tensor]:
    """pc1 patch table (H1, T_patch) and pc2 table (H1, T_disp, T_patch) for pc1's vertices at scale s."""
    spec, cloud1, table1, table2 = pc1.specs[s], pc1.clouds[s], pc1.tables[s], pc2.tables[s]
    d = cloud1.keys.shape[1] - 1
    h1 = cloud1.num_vertices
    if spec.corr_patch_radius == spec.blur_radius:
        corr_pc1 = cloud1.blur_neighbors  # the same offsets in the same cloud: the blur table (shared, read-only)
    else:
        corr_pc1 = _by_id(table1, _neighbor_slots(table1, spec.corr_patch_radius, d, pc1.packers[s], h1), h1)
    distinct, which, num_displacement, num_patch = _pair_sums(
        spec.corr_displacement_radius, spec.corr_patch_radius, d)
    # Many (displacement, patch) pairs sum to the same offset: search each distinct sum once. pc1's
    # vertices in its sorted-slot order stay sorted in pc2's packing (both order keys alike), so each
    # row of queries is sorted, apart from the keys outside pc2's range, which miss.
    by_slot = table1.slot_to_id[:h1]
    packed = pc2.packers[s].pack_shifted(cloud1.keys.index_select(0, by_slot), cloud1.vertex_batch.take(by_slot),
                                         distinct, _MISS_KEY)  # (D, H1)
    per_sum = _by_id(table1, table2.find(packed), h1, values=table2)
    corr_pc2 = per_sum.gather(1, which.to(per_sum.device).expand(per_sum.shape[0], -1))
    corr_pc2 = corr_pc2.view(-1, num_displacement, num_patch)
    return corr_pc1, corr_pc2


def _hashed_correlation_tables(pc1: CloudPyramid, pc2: CloudPyramid, s: int) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`_correlation_tables` by hash tables, every query in pc1's vertex order, with pc2's table factored
    (``LatticeScale``'s ``corr_displaced``, ``corr_patches``): one lookup per (distinct displaced key, patch
    tap)."""
    spec, cloud1, table1, table2 = pc1.specs[s], pc1.clouds[s], pc1.tables[s], pc2.tables[s]
    d = cloud1.keys.shape[1] - 1
    if spec.corr_patch_radius == spec.blur_radius:
        corr_pc1 = cloud1.blur_neighbors
    else:
        corr_pc1 = _hashed_neighbors(table1, spec.corr_patch_radius, d, pc1.packers[s])
    displacement = neighbor_offsets(spec.corr_displacement_radius, d)
    patch = neighbor_offsets(spec.corr_patch_radius, d)
    # pc1's packing holds every displaced key exactly (its margin covers the displacement and patch reach)
    displaced = hashing.KeyTable(table1.keys.unsqueeze(1) + pc1.packers[s].pack_offsets(displacement))
    vertex, tap = (torch.div(displaced.first_entry, displacement.shape[0], rounding_mode="floor"),
                   displaced.first_entry % displacement.shape[0])
    keys = cloud1.keys.index_select(0, vertex) + displacement.index_select(0, tap)
    patches = table2.find_shifted(keys, cloud1.vertex_batch.index_select(0, vertex), pc2.packers[s], patch)
    return corr_pc1, displaced.entry_id, patches


def build_lattice(pc1: Cloud, pc2: Cloud, scales: ScaleTable = PAPER_SCALES, *, mode: str = DEFAULT_MODE,
                  num_scales: Optional[int] = None, position_gradient: bool = False,
                  tables: str = "auto") -> LatticePyramid:
    """Every scale's lattice structures for a batch of cloud pairs, on the input's device.

    pc1, pc2: (B, N, d) / (B, M, d) float tensors, or lists of (N_b, d) tensors (sizes may
    differ); the batch is concatenated (see ``egoflow.lattice.types``). ``mode``: "exact"
    or "reference" (coarse scales, see DEFAULT_MODE). ``num_scales``: build only the first scales.
    Both clouds take pc1's float type (float64 if pc1 is float64, else float32).

    Every structure is a constant of the input positions, as in the authors' code, which builds
    lattices outside autograd. ``position_gradient``: scale 0's ``el_minus_gr`` keeps the autograd
    graph of the positions instead (a path the reference does not have; K = 5 refinement training
    trails or diverges with it, docs/evidence/gradient_path.md). ``tables``: how keys are numbered and
    looked up (:data:`TABLES`), the same lattice either way.
    """
    options = dict(mode=mode, num_scales=num_scales, position_gradient=position_gradient, tables=tables)
    lattice1 = build_cloud_lattice(pc1, scales, name="pc1", **options)
    lattice2 = build_cloud_lattice(pc2, scales, name="pc2", dtype=lattice1.clouds[0].barycentric.dtype, **options)
    return join_lattices(lattice1, lattice2)


def _f32(value: float) -> float:
    return float(torch.tensor(value, dtype=torch.float32))


def _check_finite(points: Tensor) -> None:
    # Beyond ~2^40 m the float -> int64 key conversion is no longer meaningful.
    bad_value, too_large = torch.stack([(~torch.isfinite(points)).any(), (points.abs() > 2.0**40).any()]).tolist()
    if bad_value:
        raise ValueError("point clouds contain NaN or infinite coordinates")
    if too_large:
        raise ValueError("point cloud coordinates exceed 2^40 in magnitude")


def _check_resolution(elevated: Tensor, spec: ScaleSpec) -> None:
    # Rounding to the lattice needs sub-unit precision: float32 below 2^22, float64 below 2^51.
    limit = 2.0**51 if elevated.dtype == torch.float64 else 2.0**22
    peak = float(elevated.detach().abs().max())  # host sync
    if peak >= limit:
        raise LatticeRangeError(
            f"elevated lattice coordinates reach {peak:.3g} at scale factor {spec.scale_factor} "
            f"(limit {limit:.3g} for {str(elevated.dtype).removeprefix('torch.')}): the point cloud extent "
            f"times the scale factor is too large"
        )
