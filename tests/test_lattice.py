"""Properties of the lattice construction, checked against plain independent computations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egoflow.lattice.build import build_lattice
from egoflow.lattice.offsets import neighbor_offsets, num_taps
from egoflow.lattice.packing import KeyPacker, LatticeRangeError
from egoflow.lattice.scales import PAPER_SCALES, ScaleSpec, ScaleTable
from egoflow.lattice.simplex import elevate, elevation_matrix, enclosing_simplex, expected_std

pytestmark = pytest.mark.usefixtures("one_thread")


# Small clouds keep each 7-scale build to milliseconds.
N1, N2 = 300, 260


def street(n: int, seed: int, dtype=torch.float32) -> torch.Tensor:
    """A small street-like cloud: ground, two facades and a box, metres (camera-like frame)."""
    rng = np.random.default_rng(seed)
    part = rng.integers(0, 4, n)
    p = np.stack([rng.uniform(-15, 15, n), rng.uniform(-5, 1.6, n), rng.uniform(0.5, 35, n)], 1)
    p[part == 0, 1] = 1.6
    p[part == 1, 0] = -15
    p[part == 2, 0] = 15
    p[part == 3] = p[part == 3] * 0.1 + (2.0, 0.5, 10.0)
    return torch.from_numpy(p).to(dtype)


def key_index(keys: torch.Tensor, batch: torch.Tensor) -> dict:
    """(sample, *key) -> vertex index."""
    return {(b,) + tuple(k): i for i, (k, b) in enumerate(zip(keys.tolist(), batch.tolist()))}


# --- offsets and scales -------------------------------------------------------


@pytest.mark.parametrize("radius", [0, 1, 2, 3])
def test_offsets_count_centre_and_symmetry(radius):
    o = neighbor_offsets(radius)
    assert o.shape == (num_taps(radius), 4) and o.shape[0] == (radius + 1) ** 4 - radius**4
    assert o[0].tolist() == [0, 0, 0, 0]
    assert (o.sum(1) == 0).all()
    rows = {tuple(r) for r in o.tolist()}
    assert len(rows) == o.shape[0]                        # distinct
    assert {tuple(-v for v in r) for r in o.tolist()} == rows  # closed under negation
    assert ((o - o[:, :1]) % 4 == 0).all()                # all coordinates congruent: a lattice vector


def test_offsets_radius2_are_sums_of_two_radius1_steps():
    r1 = neighbor_offsets(1)
    sums = {tuple(x + y for x, y in zip(a, b)) for a in r1.tolist() for b in r1.tolist()}
    assert sums == {tuple(r) for r in neighbor_offsets(2).tolist()}


def test_offsets_radius1_order():
    # Tap j = subset of directions with bits (8, 4, 2, 1) for directions (0, 1, 2, 3); step = 4 e_a - 1.
    expected = []
    for j in range(15):
        s = [(j >> (3 - a)) & 1 for a in range(4)]
        expected.append([4 * s[a] - sum(s) for a in range(4)])
    assert neighbor_offsets(1).tolist() == expected


def test_paper_scales():
    assert [s.scale_factor for s in PAPER_SCALES] == [3, 2, 1, 0.5, 0.25, 0.125, 0.0625]
    assert all(s.blur_radius == 1 for s in PAPER_SCALES)
    assert [s.has_correlation for s in PAPER_SCALES] == [False, False] + [True] * 5
    assert all(s.corr_displacement_radius == s.corr_patch_radius == 1 for s in PAPER_SCALES[2:])
    assert len(PAPER_SCALES) == 7


def test_scale_table_rows_and_errors(tmp_path):
    table = ScaleTable.from_rows([[3.0, 1.0, -1.0, -1.0], {"scale_factor": 1, "blur_radius": 1,
                                                           "corr_displacement_radius": 1, "corr_patch_radius": 1}])
    assert table[0] == ScaleSpec(3.0, 1) and table[1] == ScaleSpec(1.0, 1, 1, 1)
    with pytest.raises(ValueError, match="scale 0"):
        ScaleTable.from_rows([[0.0, 1]])
    with pytest.raises(ValueError, match="both"):
        ScaleSpec(1.0, 1, 1, -1)
    bad = tmp_path / "bad.yaml"
    bad.write_text("scales: [{scale_factor: 1, blur_radius: 1, colour: red}]\n")
    with pytest.raises(ValueError, match=str(bad)):
        ScaleTable.from_yaml(bad)


# --- one scale: simplex --------------------------------------------------------


def numpy_simplex(x: np.ndarray):
    """Adams et al.'s enclosing simplex, written plainly in float64 numpy from the paper's description."""
    d1 = x.shape[1]
    g = np.round(x / d1) * d1
    order = np.argsort(-(x - g), axis=1, kind="stable")   # descending, ties by index
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(d1)[None].repeat(len(x), 0), axis=1)
    q = (g.sum(1) / d1).round().astype(int)[:, None]
    g = g - d1 * ((q > 0) & (rank >= d1 - q)) + d1 * ((q < 0) & (rank < -q))
    rank = rank + d1 * ((q < 0) & (rank < -q)) - d1 * ((q > 0) & (rank >= d1 - q)) + q
    vertices = np.stack([g + np.where(rank < d1 - k, k, k - d1) for k in range(d1)], 1)  # (P, k, i)
    return g, vertices


def test_simplex_matches_plain_numpy_and_weights_interpolate():
    x = elevate(torch.cat([street(400, 1, torch.float64), street(400, 2, torch.float64) * 0.07]) * 3)
    s = enclosing_simplex(x)
    g, vertices = numpy_simplex(x.numpy())
    keys = s.vertex_keys.permute(2, 0, 1).numpy()  # (P, k, i)
    np.testing.assert_array_equal(keys, vertices)
    np.testing.assert_allclose(s.el_minus_gr.numpy(), x.numpy() - g, atol=1e-12)
    w = s.barycentric.numpy()
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(1), 1, atol=1e-12)
    np.testing.assert_allclose((w[:, :, None] * keys).sum(1), x.numpy(), atol=1e-9)
    assert (keys.sum(2) == 0).all()
    assert ((keys - np.arange(4)[None, :, None]) % 4 == 0).all()  # vertex k: all coordinates = k mod 4


def test_elevation_is_orthonormal_and_scaled():
    E = elevation_matrix(dtype=torch.float64)
    np.testing.assert_allclose((E.T @ E).numpy(), np.eye(3), atol=1e-7)
    np.testing.assert_allclose(E.sum(0).numpy(), 0, atol=1e-7)
    p = street(50, 3, torch.float64)
    np.testing.assert_allclose(elevate(p).numpy(), (p @ E.T * expected_std()).numpy(), atol=1e-12)


def test_float32_weights_sum_to_one():
    s = enclosing_simplex(elevate(street(500, 4) * 3))
    assert (s.barycentric >= 0).all()
    assert (s.barycentric.sum(1) - 1).abs().max() < 1e-6


# --- the pyramid ------------------------------------------------------------------


def check_pyramid(pyramid, pc1: list, pc2: list, scales: ScaleTable) -> None:
    """Every table against keys + offsets, every sample kept apart, counts consistent."""
    for s, scale in enumerate(pyramid.scales):
        for name, cloud in (("pc1", scale.pc1), ("pc2", scale.pc2)):
            keys, batch = cloud.keys.cpu(), cloud.vertex_batch.cpu()
            index = key_index(keys, batch)
            assert len(index) == cloud.num_vertices, "duplicate vertex"
            assert torch.equal(cloud.vertex_counts.cpu(), torch.bincount(batch, minlength=pyramid.batch_size))
            # first-occurrence order within each sample, samples in order
            flat = cloud.offsets.cpu().reshape(-1)
            first = torch.full((cloud.num_vertices,), flat.numel()).scatter_reduce(
                0, flat, torch.arange(flat.numel()), "amin")
            assert (first < flat.numel()).all() and (first.diff() > 0).all(), f"scale {s} {name}: vertex order"
            assert torch.equal(batch[cloud.offsets.cpu()], cloud.point_batch.cpu().unsqueeze(1).expand(-1, 4))
            offsets = neighbor_offsets(scales[s].blur_radius)
            check_table(cloud.blur_neighbors.cpu(), keys, batch, offsets, index)
        if scale.corr_pc2 is not None:
            spec = scales[s]
            patch, disp = neighbor_offsets(spec.corr_patch_radius), neighbor_offsets(spec.corr_displacement_radius)
            k1, b1 = scale.pc1.keys.cpu(), scale.pc1.vertex_batch.cpu()
            index1 = key_index(k1, b1)
            index2 = key_index(scale.pc2.keys.cpu(), scale.pc2.vertex_batch.cpu())
            check_table(scale.corr_pc1.cpu(), k1, b1, patch, index1)
            combined = (disp.unsqueeze(1) + patch.unsqueeze(0)).reshape(-1, 4)
            check_table(scale.corr_pc2.cpu().reshape(len(k1), -1), k1, b1, combined, index2)
    for s in range(1, len(pyramid)):
        assert pyramid[s].pc1.num_points == pyramid[s - 1].pc1.num_vertices
        assert torch.equal(pyramid[s].pc2.point_batch, pyramid[s - 1].pc2.vertex_batch)
    assert pyramid[0].pc1.num_points == sum(len(p) for p in pc1)
    assert pyramid[0].pc2.num_points == sum(len(p) for p in pc2)


def check_table(table, keys, batch, offsets, index) -> None:
    """table[h, j] = index of (keys[h] + offsets[j]) in the same sample, -1 exactly when absent."""
    assert table.shape == (len(keys), len(offsets))
    rows, offsets = table.tolist(), offsets.tolist()
    for h, (key, b) in enumerate(zip(keys.tolist(), batch.tolist())):
        expected = [index.get((b,) + tuple(k + d for k, d in zip(key, o)), -1) for o in offsets]
        assert rows[h] == expected, f"vertex {h}"


# Covers a patch radius other than the blur radius and radius-2 blur / displacement.
SMALL = ScaleTable.from_rows([[1.0, 1], [0.5, 1, 1, 1], [0.25, 1, 1, 2], [0.125, 2, 2, 1]])


@pytest.mark.parametrize("mode", ["exact", "reference"])
def test_tables_consistent_with_keys(mode, device):
    pc1 = [street(120, 10).to(device), street(70, 11).to(device)]
    pc2 = [street(100, 12).to(device), street(90, 13).to(device)]
    pyramid = build_lattice(pc1, pc2, SMALL, mode=mode)
    assert pyramid.batch_size == 2 and len(pyramid) == len(SMALL)
    assert pyramid[0].pc1.keys.device.type == torch.device(device).type
    check_pyramid(pyramid, pc1, pc2, SMALL)


def test_simplex_offsets_point_at_their_vertices():
    pc1, pc2 = street(N1, 20), street(N2, 21)
    pyramid = build_lattice(pc1[None], pc2[None], num_scales=2)
    for pc, cloud in ((pc1, pyramid[0].pc1), (pc2, pyramid[0].pc2)):
        simplex = enclosing_simplex(elevate(pc * PAPER_SCALES[0].scale_factor))
        assert torch.equal(cloud.keys[cloud.offsets], simplex.vertex_keys.permute(2, 0, 1))
        assert torch.equal(cloud.barycentric, simplex.barycentric)


@pytest.mark.parametrize("mode", ["exact", "reference"])
def test_batch_equals_single_builds(mode):
    pc1 = [street(N1, 30), street(N1 + 57, 31)]
    pc2 = [street(N2, 32), street(N2 - 33, 33)]
    batch = build_lattice(pc1, pc2, mode=mode)
    singles = [build_lattice(a[None], b[None], mode=mode) for a, b in zip(pc1, pc2)]
    for s, scale in enumerate(batch.scales):
        for name in ("pc1", "pc2"):
            cloud = getattr(scale, name)
            parts = [getattr(single[s], name) for single in singles]
            vertex_shift = [0, parts[0].num_vertices]
            for f in ("barycentric", "el_minus_gr", "keys"):
                assert torch.equal(getattr(cloud, f), torch.cat([getattr(p, f) for p in parts])), (s, name, f)
            for f in ("offsets", "blur_neighbors"):
                shifted = [torch.where(getattr(p, f) >= 0, getattr(p, f) + k, -1) for p, k in zip(parts, vertex_shift)]
                assert torch.equal(getattr(cloud, f), torch.cat(shifted)), (s, name, f)
            assert cloud.vertex_counts.tolist() == [p.num_vertices for p in parts]
            assert cloud.point_batch.tolist() == [0] * parts[0].num_points + [1] * parts[1].num_points
        if scale.corr_pc2 is not None:
            shift1, shift2 = singles[0][s].pc1.num_vertices, singles[0][s].pc2.num_vertices
            for f, k in (("corr_pc1", shift1), ("corr_pc2", shift2)):
                parts = [getattr(single[s], f) for single in singles]
                expected = torch.cat([parts[0], torch.where(parts[1] >= 0, parts[1] + k, -1)])
                assert torch.equal(getattr(scale, f), expected), (s, f)


def test_tensor_and_list_inputs_agree():
    pc1 = torch.stack([street(N1, 40), street(N1, 41)])
    pc2 = torch.stack([street(N2, 42), street(N2, 43)])
    a, b = build_lattice(pc1, pc2, num_scales=3), build_lattice(list(pc1), list(pc2), num_scales=3)
    assert len(a) == 3
    for s in range(3):
        assert torch.equal(a[s].pc2.blur_neighbors, b[s].pc2.blur_neighbors)
        assert torch.equal(a[s].pc1.offsets, b[s].pc1.offsets)


def test_exact_is_deterministic_and_integer():
    pc1, pc2 = street(N1, 50)[None], street(N2, 51)[None]
    a, b = build_lattice(pc1, pc2, mode="exact"), build_lattice(pc1, pc2, mode="exact")
    for s in range(len(a)):
        for f in ("keys", "offsets", "barycentric", "el_minus_gr", "blur_neighbors"):
            assert torch.equal(getattr(a[s].pc1, f), getattr(b[s].pc1, f))
    # Exact path: scale s+1's elevated positions are (f_{s+1}/f_s) times scale s's vertex keys.
    for s in range(len(a) - 1):
        nxt = a[s + 1].pc1
        elevated = nxt.el_minus_gr + nxt.keys[nxt.offsets[:, 0]]
        ratio = PAPER_SCALES[s + 1].scale_factor / PAPER_SCALES[s].scale_factor
        np.testing.assert_allclose(elevated.numpy(), (a[s].pc1.keys * ratio).numpy(), rtol=1e-6, atol=1e-5)


def test_reference_coarse_scales_follow_reprojection():
    """Reference mode's coarse positions equal the exact ones up to float32 noise."""
    pc1, pc2 = street(N1, 52)[None], street(N2, 53)[None]
    ref = build_lattice(pc1, pc2, mode="reference")
    for s in range(len(ref) - 1):
        nxt = ref[s + 1].pc2
        elevated = nxt.el_minus_gr + nxt.keys[nxt.offsets[:, 0]]
        ratio = PAPER_SCALES[s + 1].scale_factor / PAPER_SCALES[s].scale_factor
        np.testing.assert_allclose(elevated.numpy(), (ref[s].pc2.keys * ratio).numpy(), atol=1e-3)


def test_exact_and_reference_agree_at_scale0():
    pc1, pc2 = street(N1, 60)[None], street(N2, 61)[None]
    a, b = build_lattice(pc1, pc2, mode="exact", num_scales=1), build_lattice(pc1, pc2, mode="reference", num_scales=1)
    for name in ("pc1", "pc2"):
        for f in ("keys", "offsets", "barycentric", "el_minus_gr", "blur_neighbors"):
            assert torch.equal(getattr(getattr(a[0], name), f), getattr(getattr(b[0], name), f))


def test_lattice_is_a_constant_of_the_positions_by_default():
    pc1 = street(N1, 70)[None].requires_grad_(True)
    pyramid = build_lattice(pc1, street(N2, 71)[None], num_scales=2)
    assert not any(getattr(getattr(s, c), f).requires_grad for s in pyramid.scales for c in ("pc1", "pc2")
                   for f in ("el_minus_gr", "barycentric"))


def test_scale0_el_minus_gr_is_differentiable_with_position_gradient():
    pc1 = street(N1, 70)[None].requires_grad_(True)
    pc2 = street(N2, 71)[None]
    pyramid = build_lattice(pc1, pc2, num_scales=2, position_gradient=True)
    assert pyramid[0].pc1.el_minus_gr.requires_grad
    assert not pyramid[0].pc1.barycentric.requires_grad and not pyramid[1].pc1.el_minus_gr.requires_grad
    w = torch.randn(N1, 4, generator=torch.Generator().manual_seed(0))
    (pyramid[0].pc1.el_minus_gr * w).sum().backward()
    E = elevation_matrix(dtype=torch.float64)
    expected = (w.double() @ E) * expected_std() * PAPER_SCALES[0].scale_factor
    np.testing.assert_allclose(pc1.grad[0].numpy(), expected.numpy(), rtol=1e-5, atol=1e-5)


def test_range_check_raises():
    # Elevated coordinates ~3e6 (float32 still resolves them) spanning ~2e6 each: (2e6)^3 > 2^62.
    wide = street(N1, 80) * 1e4
    with pytest.raises(LatticeRangeError, match="exceed 2\\^62"):
        build_lattice(wide[None], street(N2, 81)[None], num_scales=1)
    # Beyond float32 resolution of the lattice the simplex itself is meaningless.
    with pytest.raises(LatticeRangeError, match="float32"):
        build_lattice((street(N1, 82) * 1e9)[None], street(N2, 83)[None], num_scales=1)
    packer = KeyPacker([-10, -10, -10], [10, 10, 10], margin=6, num_groups=4)
    assert packer.group_stride == 33**3
    with pytest.raises(LatticeRangeError):
        KeyPacker([0, 0, 0], [2**21, 2**21, 2**21], margin=6, num_groups=1)


def test_packing_is_additive_at_the_margin():
    lo, hi, margin = [-20, -7, 3], [15, 9, 40], 6
    packer = KeyPacker(lo, hi, margin, num_groups=3)
    corners = torch.tensor([[a, b, c, -(a + b + c)] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                            for c in (lo[2], hi[2])])
    offsets = neighbor_offsets(2)  # |o_i| <= 6
    group = torch.tensor(1)
    direct = packer.pack(corners.unsqueeze(1) + offsets.unsqueeze(0), group)
    added = packer.pack(corners, group).unsqueeze(1) + packer.pack_offsets(offsets).unsqueeze(0)
    assert torch.equal(direct, added)
    assert len(set(direct.reshape(-1).tolist())) == len({tuple(r) for r in (corners.unsqueeze(1) + offsets).reshape(-1, 4).tolist()})
    assert (direct >= packer.group_stride).all() and (direct < 2 * packer.group_stride).all()


def test_bad_inputs_raise():
    good = street(N1, 90)[None]
    with pytest.raises(ValueError, match="NaN"):
        build_lattice(good, torch.full((1, 5, 3), float("nan")))
    with pytest.raises(ValueError, match="no points"):
        build_lattice([street(5, 1), torch.zeros(0, 3)], [street(5, 2), street(5, 3)])
    with pytest.raises(ValueError, match="samples"):
        build_lattice(good, torch.cat([good, good]))
    with pytest.raises(ValueError, match="mode"):
        build_lattice(good, good, mode="fast")
    with pytest.raises(ValueError, match=r"\(B, N, d\)"):
        build_lattice(good[0], good)


def test_cpu_and_cuda_agree_in_exact_mode(device):
    if device == "cpu":
        pytest.skip("needs CUDA: compares a CUDA build with the CPU build")
    pc1 = [street(N1, 100), street(N1 + 20, 101)]
    pc2 = [street(N2, 102), street(N2 + 30, 103)]
    cpu = build_lattice(pc1, pc2, mode="exact")
    gpu = build_lattice([p.to(device) for p in pc1], [p.to(device) for p in pc2], mode="exact")
    for s in range(len(cpu)):
        for name in ("pc1", "pc2"):
            for f in ("keys", "offsets", "barycentric", "el_minus_gr", "blur_neighbors", "vertex_counts"):
                assert torch.equal(getattr(getattr(cpu[s], name), f), getattr(getattr(gpu[s], name), f).cpu()), (s, name, f)
        if cpu[s].corr_pc2 is not None:
            assert torch.equal(cpu[s].corr_pc2, gpu[s].corr_pc2.cpu())
            assert torch.equal(cpu[s].corr_pc1, gpu[s].corr_pc1.cpu())


def test_sorted_search_backends_agree():
    from egoflow.lattice.build import sorted_search

    g = torch.Generator().manual_seed(5)
    keys = torch.unique(torch.randint(-10**12, 10**12, (5000,), generator=g))
    queries = torch.cat([keys[::3] + 0, keys[::7] + 1, torch.randint(-2 * 10**12, 2 * 10**12, (3000,), generator=g)])
    queries = torch.stack([queries.sort().values, queries])  # sorted rows (the fast path) and unsorted
    a, b = sorted_search(keys, queries, "numpy"), sorted_search(keys, queries, "torch")
    assert torch.equal(a, b)
    exact = torch.isin(queries[1], keys)
    assert torch.equal(keys[a[1][exact]], queries[1][exact])


def test_vertex_table_sort_paths_agree():
    """The composite-key sort and the stable-sort fallback (huge key ranges) number vertices alike."""
    from egoflow.lattice.build import _VertexTable

    g = torch.Generator().manual_seed(6)
    packed = torch.randint(0, 500, (4000,), generator=g) * 7919
    fast, fallback = _VertexTable(packed, 500 * 7919), _VertexTable(packed, 2**62)
    for name in ("sorted_keys", "entry_slot", "id_to_slot", "first_entry"):
        assert torch.equal(getattr(fast, name), getattr(fallback, name)), name
    # first occurrence order, checked plainly
    seen = list(dict.fromkeys(packed.tolist()))
    assert fast.sorted_keys[fast.id_to_slot].tolist() == seen


def test_packing_simplices_matches_packing_their_vertices():
    simplex = enclosing_simplex(elevate(street(500, 7) * 3))
    keys = simplex.vertex_keys  # (k, i, P)
    packer = KeyPacker.for_simplices(simplex.remainder0, simplex.rank, margin=3, num_groups=2)
    group = torch.arange(500) % 2
    assert torch.equal(packer.pack_simplices(simplex.remainder0, simplex.rank, group),
                       packer.pack(keys, group, coord_dim=1))
    lo, hi = keys[:, :3].amin(dim=(0, 2)), keys[:, :3].amax(dim=(0, 2))
    assert torch.equal(packer.pack(keys, group, coord_dim=1), KeyPacker(lo.tolist(), hi.tolist(), 3, 2).pack(
        keys, group, coord_dim=1)), "for_simplices must find the exact key ranges"


def test_pack_shifted_misses_exactly_the_queries_outside_the_range():
    packer = KeyPacker([-5, -5, -5], [5, 5, 5], margin=2, num_groups=2)
    gen = torch.Generator().manual_seed(5)
    coords = torch.randint(-12, 13, (400, 3), generator=gen)  # many beyond [-7, 7], the range with margin
    keys = torch.cat([coords, -coords.sum(1, keepdim=True)], 1)
    group = torch.randint(0, 2, (400,), generator=gen)
    offsets = neighbor_offsets(2)
    queries = packer.pack_shifted(keys, group, offsets, missing=-1)
    shifted = keys.unsqueeze(0) + offsets.unsqueeze(1)                  # (T, K, 4)
    inside = ((shifted[..., :3] >= -7) & (shifted[..., :3] <= 7)).all(-1)
    assert torch.equal(queries == -1, ~inside)
    assert torch.equal(queries[inside], packer.pack(shifted, group.expand_as(inside))[inside])


def test_a_kept_cloud_joins_each_rebuilt_one():
    from egoflow.lattice.build import build_cloud_lattice, join_lattices
    pc2 = [street(150, 40), street(90, 41)]
    kept = build_cloud_lattice(pc2, SMALL)
    for shift in (0.0, 0.8, 40.0):  # overlapping, partly outside pc2's range, far from it
        pc1 = [street(120, 42) + shift, street(80, 43) - shift]
        pyramid = join_lattices(build_cloud_lattice(pc1, SMALL), kept)
        check_pyramid(pyramid, pc1, pc2, SMALL)
    few = build_cloud_lattice(pc1, SMALL, num_scales=2)
    assert len(join_lattices(few, kept)) == 2
    with pytest.raises(ValueError, match="samples"):
        join_lattices(build_cloud_lattice(pc1[:1], SMALL), kept)
    with pytest.raises(ValueError, match="scale tables"):
        join_lattices(build_cloud_lattice(pc1, PAPER_SCALES), kept)


# --- hashed tables against the sorted ones ---------------------------------------


def test_key_table_numbers_keys_by_first_occurrence():
    from egoflow.lattice.build import _MISS_KEY
    from egoflow.lattice.hashing import KeyTable

    g = torch.Generator().manual_seed(8)
    # Structured keys (a grid's strides) with many repeats, as packed lattice keys are.
    entries = torch.randint(0, 40, (6000,), generator=g) * 1_000_003 + torch.randint(0, 7, (6000,), generator=g)
    table = KeyTable(entries)
    numbers: dict[int, int] = {}
    for key in entries.tolist():
        numbers.setdefault(key, len(numbers))
    assert table.num == len(numbers)
    assert table.entry_id.tolist() == [numbers[k] for k in entries.tolist()]
    assert entries[table.first_entry].tolist() == list(numbers)
    queries = torch.cat([entries[:500], entries[:500] + 3 * 1_000_003 + 11, torch.tensor([_MISS_KEY, 0])])
    assert table.find(queries.view(2, -1)).view(-1).tolist() == [numbers.get(k, -1) for k in queries.tolist()]


def _assert_same_pyramid(a, b) -> None:
    assert len(a) == len(b)
    fields = ("barycentric", "offsets", "el_minus_gr", "blur_neighbors", "keys", "point_batch", "vertex_batch",
              "vertex_counts")
    for s, (x, y) in enumerate(zip(a.scales, b.scales)):
        for cloud in ("pc1", "pc2"):
            for name in fields:
                assert torch.equal(getattr(getattr(x, cloud), name), getattr(getattr(y, cloud), name)), (s, cloud, name)
        for name in ("corr_pc1", "corr_pc2"):
            u, v = getattr(x, name), getattr(y, name)
            assert (u is None) == (v is None) and (u is None or torch.equal(u, v)), (s, name)


@pytest.mark.parametrize("tables", ["hashed", "sorted"])
def test_correlation_tables_factor_over_the_distinct_displaced_keys(tables):
    """corr_pc2 == patches[displaced]: the hashed build numbers the displaced keys h + o_i by first occurrence
    (a few per vertex: neighbours share them); a sorted build's table is factored by its distinct rows."""
    pc1 = [street(N1, 20), street(N2 - 40, 21)]
    pc2 = [street(N2, 22), street(N1 - 60, 23)]
    pyramid = build_lattice(pc1, pc2, PAPER_SCALES, tables=tables)
    scales = [scale for scale in pyramid.scales if scale.corr_pc2 is not None]
    assert scales
    for scale in scales:
        displaced, patches = scale.correlation_patches()
        assert torch.equal(patches[displaced], scale.corr_pc2)
        rows = patches[(patches >= 0).any(1)]
        assert torch.unique(rows, dim=0).shape[0] == rows.shape[0]  # no two displaced keys read the same patch
        n, displacements = displaced.shape
        assert displacements * n >= 2 * patches.shape[0]
        if tables == "hashed":
            flat = displaced.reshape(-1).tolist()
            assert sorted(set(flat), key=flat.index) == list(range(patches.shape[0]))  # first occurrence
            assert patches.shape[0] == len(set(flat))


@pytest.mark.parametrize("mode", ["exact", "reference"])
@pytest.mark.parametrize("scales", [SMALL, PAPER_SCALES], ids=["small-table", "paper"])
def test_hashed_tables_build_the_sorted_lattice(mode, scales):
    """Same numbering, neighbours and correlation tables, also for a cloud joined far outside pc2's range."""
    from egoflow.lattice.build import build_cloud_lattice, join_lattices

    pc1 = [street(N1, 20), street(N2 - 40, 21)]
    pc2 = [street(N2, 22), street(N1 - 60, 23)]
    _assert_same_pyramid(build_lattice(pc1, pc2, scales, mode=mode, tables="hashed"),
                         build_lattice(pc1, pc2, scales, mode=mode, tables="sorted"))
    for shift in (0.8, 40.0):
        moved = [p + shift for p in pc1]
        joined = {t: join_lattices(build_cloud_lattice(moved, scales, mode=mode, tables=t),
                                   build_cloud_lattice(pc2, scales, mode=mode, tables=t)) for t in ("hashed", "sorted")}
        _assert_same_pyramid(joined["hashed"], joined["sorted"])


def test_lattice_tables_option_is_checked():
    from egoflow.lattice.build import build_cloud_lattice, join_lattices

    pc = [street(80, 30)]
    with pytest.raises(ValueError, match="unknown lattice tables"):
        build_lattice(pc, pc, SMALL, tables="dense")
    with pytest.raises(ValueError, match="hashed and sorted"):
        join_lattices(build_cloud_lattice(pc, SMALL, tables="hashed"), build_cloud_lattice(pc, SMALL, tables="sorted"))


def test_compiled_simplex_loops_match_the_tensor_ops():
    """Ranks (ties included), the vertex range the packer fits and the packed entries, against the tensor ops."""
    from egoflow.lattice import hashing
    from egoflow.lattice.simplex import ranks_by_comparison

    points = torch.cat([street(400, 50) * 3, torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.5, -0.5, 2.0]])])
    elevated = elevate(points)
    elevated[:40] = torch.round(elevated[:40])  # residual ties
    x = elevated.t().contiguous()
    g = torch.round(x / 4) * 4
    for a, b in zip(hashing.simplex_ranks(x - g, g), ranks_by_comparison(x - g, g)):
        assert torch.equal(a, b)
    simplex = enclosing_simplex(elevated)
    lo, hi = hashing.vertex_range(simplex.remainder0, simplex.rank)
    packer = KeyPacker.for_simplices(simplex.remainder0, simplex.rank, margin=3, num_groups=2)
    assert torch.equal(packer.digit_base, torch.tensor(lo) - 3)
    assert torch.equal(packer.digit_radix, torch.tensor(hi) - torch.tensor(lo) + 7)
    group = torch.arange(points.shape[0]) % 2
    entries = hashing.pack_entries(simplex.remainder0, simplex.rank, group, packer.digit_base, packer.digit_strides,
                                   packer.group_stride)
    assert torch.equal(entries, packer.pack_simplices(simplex.remainder0, simplex.rank, group).t().reshape(-1))
    some = torch.tensor([0, 5, 17, 4 * 400 + 3])
    assert torch.equal(hashing.entry_keys(simplex.remainder0, simplex.rank, some),
                       simplex.vertex_keys_of(some // 4, some % 4))
