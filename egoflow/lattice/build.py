"""Build the whole lattice pyramid of a batch of cloud pairs on the input's device.

Both clouds of every sample are hashed together, one sort per scale: the packed
key's top digit is the group ``cloud·B + sample`` (pc1 groups first), so each
group keeps its own table while pc1's correlation queries find pc2's keys by
shifting the group digit. Vertices are numbered in order of first occurrence
(scanning points, then the d+1 vertices of each point), the reference's hash
order; as groups are laid out in that same order, the ids of pc1 come first,
sample by sample, then those of pc2, which is the concatenated batch layout of
``egoflow.lattice.types``.
"""

from __future__ import annotations

from typing import Optional, Sequence, Union

import torch
from torch import Tensor

from egoflow.lattice.offsets import neighbor_offsets
from egoflow.lattice.packing import KeyPacker
from egoflow.lattice.scales import PAPER_SCALES, ScaleSpec, ScaleTable
from egoflow.lattice.simplex import (
    elevate,
    enclosing_simplex,
    exact_next_elevated,
    reference_next_points,
)
from egoflow.lattice.types import CloudLattice, LatticePyramid, LatticeScale

MODES = ("exact", "reference")
# Default "exact": coarse scales come from integer keys, (f'/f)·key, so every device
# and every batch composition gives the same lattice, without the reference's float
# noise (exact ties and "phantom" vertices of total weight < 1e-4, LATTICE_NOTES).
# Scale 0 is identical in both modes. Use "reference" to reproduce the published
# code's coarse lattices (golden vectors, checkpoints trained on them).
DEFAULT_MODE = "exact"

Cloud = Union[Tensor, Sequence[Tensor]]


def _flatten(cloud: Cloud, name: str) -> tuple[Tensor, Tensor, list[int]]:
    """(B, N, d) tensor or list of (N_b, d) -> (P, d) concatenated points, (P,) sample ids, sizes."""
    if isinstance(cloud, Tensor):
        if cloud.dim() != 3:
            raise ValueError(f"{name} must be (B, N, d) or a list of (N_b, d) tensors, got shape {tuple(cloud.shape)}")
        parts = list(cloud.unbind(0))
    else:
        parts = list(cloud)
        if not parts or not all(isinstance(p, Tensor) and p.dim() == 2 for p in parts):
            raise ValueError(f"{name} must be (B, N, d) or a non-empty list of (N_b, d) tensors")
    sizes = [p.shape[0] for p in parts]
    if min(sizes) == 0:
        raise ValueError(f"{name}: sample {sizes.index(0)} has no points")
    points = torch.cat(parts) if len(parts) > 1 else parts[0]
    batch = torch.repeat_interleave(
        torch.arange(len(parts), device=points.device), torch.tensor(sizes, device=points.device)
    )
    return points, batch, sizes


def _lookup(sorted_keys: Tensor, slot_to_id: Tensor, queries: Tensor) -> Tensor:
    """Vertex id of each packed query, -1 where the key is not in the lattice."""
    slot = torch.searchsorted(sorted_keys, queries).clamp_(max=sorted_keys.numel() - 1)
    return torch.where(sorted_keys[slot] == queries, slot_to_id[slot], -1)


def _neighbor_table(sorted_keys: Tensor, slot_to_id: Tensor, offsets: Tensor, packer: KeyPacker) -> Tensor:
    """(U, T) id of (vertex + offset_j) for every vertex, in id order; column 0 = the vertex.

    Offsets come in ± pairs, and a + o = b exactly when b - o = a, so only one of each
    pair is searched and its hits are scattered into the opposite tap.
    """
    num = sorted_keys.numel()
    taps = offsets.shape[0]
    table = torch.full((num, taps), -1, dtype=torch.int64, device=sorted_keys.device)
    rows = torch.arange(num, device=sorted_keys.device)
    table[:, 0] = rows
    if taps == 1:
        return table
    matches = (offsets.unsqueeze(1) == -offsets.unsqueeze(0)).all(-1)  # [j, j']: o_j = -o_j' (CPU, tiny)
    negation = matches.float().argmax(1).tolist()
    searched = [j for j in range(1, taps) if j < negation[j]]  # over the taps, not the vertices
    searched_t = torch.tensor(searched, device=sorted_keys.device)
    mirrored = torch.tensor([negation[j] for j in searched], device=sorted_keys.device)
    step = packer.pack_offsets(offsets[searched])
    # Query in sorted-key order (cache-friendly binary searches), then place rows by id.
    found = _lookup(sorted_keys, slot_to_id, sorted_keys.unsqueeze(1) + step.unsqueeze(0))
    ids = slot_to_id.unsqueeze(1).expand_as(found)
    table[ids, searched_t.expand_as(found)] = found
    hit = found >= 0
    table[found[hit], mirrored.expand_as(found)[hit]] = ids[hit]
    return table


def _cloud(weights, offsets, el_minus_gr, blur, keys, point_batch, vertex_batch, counts) -> CloudLattice:
    return CloudLattice(
        barycentric=weights, offsets=offsets, el_minus_gr=el_minus_gr, blur_neighbors=blur,
        keys=keys, point_batch=point_batch, vertex_batch=vertex_batch, vertex_counts=counts,
    )


def _build_scale(elevated: Tensor, point_group: Tensor, num_pc1_points: int, batch_size: int,
                 spec: ScaleSpec) -> tuple[LatticeScale, Tensor, Tensor, int]:
    """One scale for both clouds of the batch; also returns the vertex keys and groups and pc1's vertex count."""
    device = elevated.device
    d1 = elevated.shape[1]
    d = d1 - 1
    simplex = enclosing_simplex(elevated)
    packer = KeyPacker.for_keys(simplex.vertex_keys, d * spec.max_offset_steps, 2 * batch_size)
    packed = packer.pack(simplex.vertex_keys, point_group.unsqueeze(1)).reshape(-1)

    sorted_keys, inverse = torch.unique(packed, sorted=True, return_inverse=True)
    num_vertices = sorted_keys.numel()
    first = torch.full((num_vertices,), packed.numel(), dtype=torch.int64, device=device)
    first.scatter_reduce_(0, inverse, torch.arange(packed.numel(), device=device), "amin")
    id_to_slot = torch.argsort(first)
    slot_to_id = torch.empty_like(id_to_slot)
    slot_to_id[id_to_slot] = torch.arange(num_vertices, device=device)

    vertex_keys = simplex.vertex_keys.reshape(-1, d1)[first[id_to_slot]]
    vertex_group = torch.div(sorted_keys[id_to_slot], packer.group_stride, rounding_mode="floor")
    group_counts = torch.bincount(vertex_group, minlength=2 * batch_size)
    h1 = int(group_counts[:batch_size].sum())  # host sync: table sizes

    point_vertex = slot_to_id[inverse].view(-1, d1)
    blur = _neighbor_table(sorted_keys, slot_to_id, neighbor_offsets(spec.blur_radius, d), packer)

    p1 = num_pc1_points
    pc1 = _cloud(
        simplex.barycentric[:p1], point_vertex[:p1], simplex.el_minus_gr[:p1], blur[:h1],
        vertex_keys[:h1], point_group[:p1], vertex_group[:h1], group_counts[:batch_size],
    )
    pc2 = _cloud(
        simplex.barycentric[p1:], point_vertex[p1:] - h1, simplex.el_minus_gr[p1:],
        torch.where(blur[h1:] >= 0, blur[h1:] - h1, -1), vertex_keys[h1:],
        point_group[p1:] - batch_size, vertex_group[h1:] - batch_size, group_counts[batch_size:],
    )
    scale = LatticeScale(spec.scale_factor, pc1, pc2)
    if spec.has_correlation:
        scale.corr_pc1, scale.corr_pc2 = _correlation_tables(
            sorted_keys, slot_to_id, h1, batch_size, spec, d, packer, blur, spec.blur_radius
        )
    return scale, vertex_keys, vertex_group, h1


def _correlation_tables(sorted_keys, slot_to_id, h1, batch_size, spec, d, packer, blur, blur_radius):
    patch = neighbor_offsets(spec.corr_patch_radius, d)
    if spec.corr_patch_radius == blur_radius:
        corr_pc1 = blur[:h1]  # the same offsets in the same cloud: the blur table
    else:
        corr_pc1 = _neighbor_table(sorted_keys[:h1], slot_to_id[:h1], patch, packer)
    displacement = neighbor_offsets(spec.corr_displacement_radius, d)
    combined = (displacement.unsqueeze(1) + patch.unsqueeze(0)).reshape(-1, d + 1)
    # Many (displacement, patch) pairs sum to the same offset: search each distinct sum once.
    distinct, which = torch.unique(combined, dim=0, return_inverse=True)
    # pc1's keys are the first h1 sorted slots (pc1 groups sort first); the group digit moves to pc2's.
    queries = sorted_keys[:h1].unsqueeze(1) + (batch_size * packer.group_stride + packer.pack_offsets(distinct))
    found = _lookup(sorted_keys, slot_to_id, queries)
    found = torch.where(found >= 0, found - h1, -1)
    by_id = torch.empty_like(found)
    by_id[slot_to_id[:h1]] = found
    corr_pc2 = by_id[:, which.to(found.device)].view(h1, displacement.shape[0], patch.shape[0])
    return corr_pc1, corr_pc2


def build_lattice(pc1: Cloud, pc2: Cloud, scales: ScaleTable = PAPER_SCALES, *, mode: str = DEFAULT_MODE,
                  num_scales: Optional[int] = None) -> LatticePyramid:
    """Every scale's lattice structures for a batch of cloud pairs, on the input's device.

    pc1, pc2: (B, N, d) / (B, M, d) float tensors, or lists of (N_b, d) tensors (sizes may
    differ); the batch is concatenated (see ``egoflow.lattice.types``). ``mode``: "exact"
    or "reference" (coarse scales, see DEFAULT_MODE). ``num_scales``: build only the first scales.

    Everything is a constant except scale 0's ``el_minus_gr``, which keeps the autograd
    graph of the input positions (the pose refinement differentiates through it).
    """
    if mode not in MODES:
        raise ValueError(f"unknown lattice mode {mode!r}; choose from {', '.join(MODES)}")
    specs = scales.specs if num_scales is None else scales.specs[:num_scales]
    if not specs:
        raise ValueError(f"num_scales must be >= 1, got {num_scales}")
    points1, batch1, sizes1 = _flatten(pc1, "pc1")
    points2, batch2, sizes2 = _flatten(pc2, "pc2")
    if len(sizes1) != len(sizes2):
        raise ValueError(f"pc1 has {len(sizes1)} samples but pc2 has {len(sizes2)}")
    if points1.shape[1] != points2.shape[1] or points1.device != points2.device:
        raise ValueError("pc1 and pc2 must have the same number of coordinates and the same device")
    batch_size = len(sizes1)
    dtype = torch.float64 if points1.dtype == torch.float64 else torch.float32
    points = torch.cat([points1, points2]).to(dtype)
    _check_finite(points)

    f0 = spec_factor = specs[0].scale_factor
    scaled = points * f0 if dtype == torch.float64 else (points.double() * _f32(f0)).float()
    elevated = elevate(scaled)
    group = torch.cat([batch1, batch2 + batch_size])
    num_pc1 = points1.shape[0]
    out = []
    for s, spec in enumerate(specs):
        scale, vertex_keys, group, num_pc1 = _build_scale(elevated, group, num_pc1, batch_size, spec)
        out.append(scale)
        if s + 1 < len(specs):
            f_next = specs[s + 1].scale_factor
            if mode == "exact":
                elevated = exact_next_elevated(vertex_keys, spec_factor, f_next, dtype)
            else:
                elevated = elevate(reference_next_points(vertex_keys, spec_factor, f_next, dtype))
            spec_factor = f_next
    return LatticePyramid(scales=out, batch_size=batch_size)


def _f32(value: float) -> float:
    return float(torch.tensor(value, dtype=torch.float32))


def _check_finite(points: Tensor) -> None:
    # Beyond ~2^40 m the float -> int64 key conversion is no longer meaningful.
    bad_value, too_large = torch.stack([(~torch.isfinite(points)).any(), (points.abs() > 2.0**40).any()]).tolist()
    if bad_value:
        raise ValueError("point clouds contain NaN or infinite coordinates")
    if too_large:
        raise ValueError("point cloud coordinates exceed 2^40 in magnitude")
