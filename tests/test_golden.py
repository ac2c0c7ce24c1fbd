"""Golden tests: our lattice, layers, networks and metrics against arrays produced by running the published
reference implementations (laoreja/HPLFlowNet, ivantishchenko/HPLFlowNet) on the CPU.

The golden directory is tests/golden by default (tests/golden/README.md describes every array), any other
through EGOFLOW_GOLDEN_DIR. Every size, count and weight comes from the files, so a held-out set in the
documented format works too; a file the directory lacks fails its tests, or skips them with the reason
under EGOFLOW_ALLOW_MISSING_GOLDEN=1 (tests/conftest.py). Tests are named after the file they read:
test_lattice_* (lattice.npz), test_bcl_* (bcl.npz), test_hplflownet_* / test_posenet_* / test_egoflow_*
(hplflownet_w8.npz, posenet_w8.npz, egoflow_w8_k2.npz), test_metrics_* (metrics.npz).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egoflow import geometry, metrics
from egoflow.published_import import load_reference_flow, load_reference_model, load_reference_pose
from egoflow.lattice.build import build_lattice
from egoflow.lattice.offsets import neighbor_offsets
from egoflow.lattice.scales import ScaleTable
from egoflow.lattice.simplex import elevate, elevation_matrix, enclosing_simplex, expected_std, reference_next_points
from egoflow.lattice.types import CloudLattice, LatticePyramid, LatticeScale
from egoflow.layers.bcl import DownBCL, UpBCL
from egoflow.layers.corr import CorrBCL
from egoflow.layers.lattice_ops import splat
from egoflow.layers.published_weights import reference_widths
from egoflow.models.egoflow_net import EgoFlowNet, lattice_scales
from egoflow.models.hplflownet import HPLFlowNet
from egoflow.models.posenet import PoseNet
from egoflow.models.config import load_model_config
from egoflow.models.published_layout import flow_reference_modules, pose_reference_modules

pytestmark = pytest.mark.usefixtures("one_thread")


def test_a_missing_golden_file_fails_unless_skipping_is_allowed(load_golden, golden_file, tmp_path, monkeypatch):
    """A clone without the vectors must not pass green: absent files fail, and skip only when allowed."""
    monkeypatch.setenv("EGOFLOW_GOLDEN_DIR", str(tmp_path))
    monkeypatch.delenv("EGOFLOW_ALLOW_MISSING_GOLDEN", raising=False)
    with pytest.raises(pytest.fail.Exception, match="metrics.npz not present"):
        load_golden("metrics.npz")
    monkeypatch.setenv("EGOFLOW_ALLOW_MISSING_GOLDEN", "1")
    with pytest.raises(pytest.skip.Exception, match="metrics.npz not present"):
        golden_file("metrics.npz")
    np.savez(tmp_path / "metrics.npz", x=np.arange(3))
    assert load_golden("metrics.npz")["x"].tolist() == [0, 1, 2]


# ====================================================================================================
# lattice.npz: the data-side lattice generator
# ====================================================================================================

FLOAT_ATOL = 1e-6  # golden README: lattice floats bitwise or <= 1e-6


@pytest.fixture(scope="module")
def lattice_golden(load_golden) -> dict:
    return load_golden("lattice.npz")


def _num_scales(g: dict) -> int:
    return sum(1 for key in g if key.endswith("_pc1_hash_cnt"))


def _scales(g: dict) -> ScaleTable:
    return ScaleTable.from_rows(g["scales_filter_map"][: _num_scales(g)].tolist())


def _clouds(g: dict) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(g["pc1"]).t()[None], torch.from_numpy(g["pc2"]).t()[None]


def _vertex_keys(g: dict, s: int, c: str) -> np.ndarray:
    """(H, d+1) key of each golden vertex, in hash order, from the per-point keys and offsets."""
    keys, offsets = g[f"s{s}_{c}_keys"], g[f"s{s}_{c}_lattice_offset"]
    table = np.zeros((int(g[f"s{s}_{c}_hash_cnt"]), keys.shape[0]), dtype=np.int64)
    table[offsets.reshape(-1)] = keys.transpose(2, 1, 0).reshape(-1, keys.shape[0])
    return table


@pytest.fixture(scope="module")
def pyramids(lattice_golden) -> dict:
    pc1, pc2 = _clouds(lattice_golden)
    return {mode: build_lattice(pc1, pc2, _scales(lattice_golden), mode=mode) for mode in ("exact", "reference")}


def _check_cloud(g: dict, s: int, c: str, cloud) -> None:
    where = f"scale {s} {c}"
    assert cloud.num_vertices == int(g[f"s{s}_{c}_hash_cnt"]), f"{where}: hash count"
    np.testing.assert_array_equal(cloud.offsets.numpy().T, g[f"s{s}_{c}_lattice_offset"], err_msg=f"{where}: lattice_offset")
    np.testing.assert_array_equal(cloud.keys.numpy(), _vertex_keys(g, s, c), err_msg=f"{where}: vertex keys")
    np.testing.assert_array_equal(
        cloud.keys[cloud.offsets].permute(2, 0, 1).numpy(), g[f"s{s}_{c}_keys"], err_msg=f"{where}: simplex keys")
    np.testing.assert_allclose(cloud.barycentric.numpy().T, g[f"s{s}_{c}_barycentric"], rtol=0, atol=FLOAT_ATOL,
                               err_msg=f"{where}: barycentric")
    np.testing.assert_allclose(cloud.el_minus_gr.detach().numpy().T, g[f"s{s}_{c}_el_minus_gr"], rtol=0,
                               atol=FLOAT_ATOL, err_msg=f"{where}: el_minus_gr")
    np.testing.assert_array_equal(cloud.blur_neighbors.numpy().T, g[f"s{s}_{c}_blur_neighbors"],
                                  err_msg=f"{where}: blur_neighbors")


def test_lattice_constants(lattice_golden):
    np.testing.assert_array_equal(elevation_matrix().numpy(), lattice_golden["elevate_mat"])
    assert expected_std() == pytest.approx(float(lattice_golden["expected_std"]), rel=1e-15)
    np.testing.assert_array_equal(neighbor_offsets(1).numpy(), lattice_golden["filter_offsets_r1"])


@pytest.mark.parametrize("mode", ["exact", "reference"])
def test_lattice_scale0_exact(lattice_golden, pyramids, mode):
    for c in ("pc1", "pc2"):
        _check_cloud(lattice_golden, 0, c, getattr(pyramids[mode][0], c))


def test_lattice_reference_every_scale(lattice_golden, pyramids):
    pyramid = pyramids["reference"]
    assert len(pyramid) == _num_scales(lattice_golden)
    for s in range(_num_scales(lattice_golden)):
        for c in ("pc1", "pc2"):
            _check_cloud(lattice_golden, s, c, getattr(pyramid[s], c))


def test_lattice_reference_corr_indices(lattice_golden, pyramids):
    pyramid = pyramids["reference"]
    checked = 0
    for s in range(_num_scales(lattice_golden)):
        if f"s{s}_pc2_corr_indices" not in lattice_golden:
            assert pyramid[s].corr_pc2 is None, f"scale {s}: correlation tables where the reference has none"
            continue
        np.testing.assert_array_equal(pyramid[s].corr_pc1.numpy().T, lattice_golden[f"s{s}_pc1_corr_indices"],
                                      err_msg=f"scale {s}: pc1_corr_indices")
        np.testing.assert_array_equal(pyramid[s].corr_pc2.permute(1, 2, 0).numpy(), lattice_golden[f"s{s}_pc2_corr_indices"],
                                      err_msg=f"scale {s}: pc2_corr_indices")
        checked += 1
    if checked == 0:
        pytest.skip("this golden set has no correlation scale")


def test_lattice_reference_next_scale_points(lattice_golden):
    """Scale s+1's points from scale s's golden vertices, bit for bit (README step 10)."""
    factors = lattice_golden["scales_filter_map"][:, 0]
    for s in range(1, _num_scales(lattice_golden)):
        for c in ("pc1", "pc2"):
            keys = torch.from_numpy(_vertex_keys(lattice_golden, s - 1, c))
            points = reference_next_points(keys, float(factors[s - 1]), float(factors[s]))
            np.testing.assert_array_equal(points.numpy().T, lattice_golden[f"s{s}_{c}_points"], err_msg=f"scale {s} {c}")


def test_lattice_simplex_from_stored_points(lattice_golden):
    """Each scale on its own: elevation and simplex from the stored points reproduce that scale's arrays."""
    for s in range(_num_scales(lattice_golden)):
        for c in ("pc1", "pc2"):
            simplex = enclosing_simplex(elevate(torch.from_numpy(lattice_golden[f"s{s}_{c}_points"]).t()))
            np.testing.assert_array_equal(simplex.vertex_keys.permute(1, 2, 0).numpy(), lattice_golden[f"s{s}_{c}_keys"],
                                          err_msg=f"scale {s} {c}: keys")
            np.testing.assert_allclose(simplex.barycentric.numpy().T, lattice_golden[f"s{s}_{c}_barycentric"], rtol=0,
                                       atol=FLOAT_ATOL, err_msg=f"scale {s} {c}: barycentric")
            np.testing.assert_allclose(simplex.el_minus_gr.numpy().T, lattice_golden[f"s{s}_{c}_el_minus_gr"], rtol=0,
                                       atol=FLOAT_ATOL, err_msg=f"scale {s} {c}: el_minus_gr")


# ====================================================================================================
# bcl.npz: splat+blur, blur+slice, correlation layers
# ====================================================================================================

TOLERANCE = 1e-5


@pytest.fixture(scope="module")
def bcl_golden(load_golden) -> dict:
    return load_golden("bcl.npz")


def channels_last(array: np.ndarray, device: str) -> torch.Tensor:
    """Golden ``(1, C, N)`` -> ``(N, C)``; ``(1, I, J, H)`` -> ``(H, I, J)``."""
    tensor = torch.from_numpy(array[0])
    return tensor.permute(tensor.dim() - 1, *range(tensor.dim() - 1)).contiguous().to(device)


def state_dict(bcl_golden: dict, layer: str) -> dict[str, torch.Tensor]:
    prefix = f"{layer}/sd/"
    return {k[len(prefix):]: torch.from_numpy(v) for k, v in bcl_golden.items() if k.startswith(prefix)}


def cloud(barycentric: torch.Tensor, offsets: torch.Tensor, num_vertices: int,
          blur_neighbors: torch.Tensor | None = None) -> CloudLattice:
    """A CloudLattice from golden arrays; fields the layers do not read are placeholders of the right length."""
    device = barycentric.device
    points, vertices = barycentric.shape[0], num_vertices
    if blur_neighbors is None:
        blur_neighbors = torch.full((vertices, 1), -1, dtype=torch.int64, device=device)
    return CloudLattice(
        barycentric=barycentric, offsets=offsets,
        el_minus_gr=torch.zeros_like(barycentric), blur_neighbors=blur_neighbors,
        keys=torch.zeros((vertices, barycentric.shape[1]), dtype=torch.int64, device=device),
        point_batch=torch.zeros(points, dtype=torch.int64, device=device),
        vertex_batch=torch.zeros(vertices, dtype=torch.int64, device=device),
        vertex_counts=torch.tensor([vertices], device=device))


def relative_error(ours: torch.Tensor, expected: np.ndarray) -> float:
    expected = torch.as_tensor(expected, dtype=torch.float64)
    return float((ours.detach().cpu().double() - expected).abs().max() / expected.abs().max().clamp_min(1e-30))


def channel_sum_error(ours: torch.Tensor, expected: np.ndarray) -> float:
    """Per-channel sums over vertices (axis 0 of ``ours``), relative to the sum of magnitudes."""
    ours = ours.detach().cpu().double()
    return float(((ours.sum(0) - torch.from_numpy(expected)).abs() / ours.abs().sum(0).clamp_min(1e-30)).max())


def test_bcl_splat_s0(bcl_golden, device):
    features = channels_last(bcl_golden["splat_s0/pc1/features"], device)
    barycentric = channels_last(bcl_golden["splat_s0/pc1/in_barycentric"], device)
    offsets = channels_last(bcl_golden["splat_s0/pc1/in_lattice_offset"], device)
    neighbors = channels_last(bcl_golden["splat_s0/pc1/blur_neighbors"], device)
    sd = state_dict(bcl_golden, "splat_s0")
    lattice = cloud(barycentric, offsets, neighbors.shape[0], neighbors)

    splatted = splat(features, barycentric, offsets, lattice.num_vertices)
    assert relative_error(splatted, bcl_golden["splat_s0/pc1/splatted"][0].T) < TOLERANCE

    layer = DownBCL(features.shape[1], reference_widths(sd, "blur_conv"), taps=neighbors.shape[1])
    layer.load_reference_state_dict(sd)
    out = layer.to(device)(features, lattice)
    assert out.shape == bcl_golden["splat_s0/pc1/out"][0].T.shape
    assert relative_error(out, bcl_golden["splat_s0/pc1/out"][0].T) < TOLERANCE


def test_bcl_slice_s1(bcl_golden, device):
    table = channels_last(bcl_golden["slice_s1/features"], device)
    neighbors = channels_last(bcl_golden["slice_s1/blur_neighbors"], device)
    barycentric = channels_last(bcl_golden["slice_s1/out_barycentric"], device)
    offsets = channels_last(bcl_golden["slice_s1/out_lattice_offset"], device)
    sd = state_dict(bcl_golden, "slice_s1")
    layer = UpBCL(table.shape[1], reference_widths(sd, "blur_conv"), taps=neighbors.shape[1])
    layer.load_reference_state_dict(sd)
    layer = layer.to(device)
    lattice = cloud(barycentric, offsets, neighbors.shape[0], neighbors)

    blurred = layer.blur(table, neighbors)
    head = bcl_golden["slice_s1/blurred_head"][0]
    assert relative_error(blurred[: head.shape[1]], head.T) < TOLERANCE
    assert channel_sum_error(blurred, bcl_golden["slice_s1/blurred_chsum"]) < TOLERANCE

    out = layer(table, lattice)
    assert out.shape == bcl_golden["slice_s1/out"][0].T.shape
    assert relative_error(out, bcl_golden["slice_s1/out"][0].T) < TOLERANCE


def correlation_inputs(bcl_golden: dict, layer: str, device: str):
    feat1 = channels_last(bcl_golden[f"{layer}/feat1"], device)
    feat2 = channels_last(bcl_golden[f"{layer}/feat2"], device)
    corr_pc1 = channels_last(bcl_golden[f"{layer}/pc1_corr_indices"], device)
    corr_pc2 = channels_last(bcl_golden[f"{layer}/pc2_corr_indices"], device)
    prev = None
    if f"{layer}/prev_corr_feat" in bcl_golden:
        prev = channels_last(bcl_golden[f"{layer}/prev_corr_feat"], device)
        barycentric = channels_last(bcl_golden[f"{layer}/barycentric1"], device)
        offsets = channels_last(bcl_golden[f"{layer}/lattice_offset1"], device)
    else:  # no previous correlation: the pc1 point tables are not read
        barycentric = torch.zeros((0, 4), device=device)
        offsets = torch.zeros((0, 4), dtype=torch.int64, device=device)
    scale = LatticeScale(
        scale_factor=0.0,
        pc1=cloud(barycentric, offsets, feat1.shape[0]),
        pc2=cloud(torch.zeros((0, 4), device=device), torch.zeros((0, 4), dtype=torch.int64, device=device),
                  feat2.shape[0]),
        corr_pc1=corr_pc1, corr_pc2=corr_pc2)
    sd = state_dict(bcl_golden, layer)
    module = CorrBCL(feat1.shape[1], 0 if prev is None else prev.shape[1],
                     reference_widths(sd, "corr_conv"), reference_widths(sd, "blur_conv"),
                     patch_taps=corr_pc2.shape[2], displacement_taps=corr_pc2.shape[1])
    module.load_reference_state_dict(sd)
    return module.to(device), feat1, feat2, scale, prev


def test_bcl_corr_s2(bcl_golden, device):
    module, feat1, feat2, scale, prev = correlation_inputs(bcl_golden, "corr_s2", device)
    patch = module.patch_correlation(feat1, feat2, scale.corr_pc1, scale.corr_pc2)  # (H1, I, C)
    head = bcl_golden["corr_s2/patch_corr_head"][0]                                   # (C, I, n)
    assert relative_error(patch[: head.shape[2]].permute(2, 1, 0), head) < TOLERANCE
    assert channel_sum_error(patch.permute(0, 2, 1), bcl_golden["corr_s2/patch_corr_chsum"]) < TOLERANCE

    out = module(feat1, feat2, scale, prev)
    assert out.shape == bcl_golden["corr_s2/out"][0].T.shape
    assert relative_error(out, bcl_golden["corr_s2/out"][0].T) < TOLERANCE


def test_bcl_corr_s3(bcl_golden, device):
    module, feat1, feat2, scale, prev = correlation_inputs(bcl_golden, "corr_s3", device)
    out = module(feat1, feat2, scale, prev)
    assert out.shape == bcl_golden["corr_s3/out"][0].T.shape
    assert relative_error(out, bcl_golden["corr_s3/out"][0].T) < TOLERANCE


# ====================================================================================================
# hplflownet_w8.npz, posenet_w8.npz, egoflow_w8_k2.npz: the reduced networks
# ====================================================================================================

def _state_dict(g: dict, prefix: str = "sd/") -> dict[str, torch.Tensor]:
    return {k[len(prefix):]: torch.from_numpy(v) for k, v in g.items() if k.startswith(prefix)}


def _cloud(g: dict) -> torch.Tensor:
    """Golden (1, 3, N) channels-first -> our (1, N, 3)."""
    return torch.from_numpy(g).transpose(1, 2).contiguous()


def _stored_cloud(lat: dict, s: int, c: str) -> CloudLattice:
    key = f"s{s}_{c}_"
    t = lambda name: torch.from_numpy(np.ascontiguousarray(lat[key + name]))
    offsets = t("lattice_offset").T.contiguous()
    keys = t("keys")  # (d+1, N, d+1 vertices): vertex keys of each point; vertex h's key from any point using it
    h = int(lat[key + "hash_cnt"])
    vertex_keys = torch.zeros(h, keys.shape[0], dtype=torch.int64)
    vertex_keys[offsets.reshape(-1)] = keys.permute(1, 2, 0).reshape(-1, keys.shape[0])
    return CloudLattice(
        barycentric=t("barycentric").T.contiguous(), offsets=offsets, el_minus_gr=t("el_minus_gr").T.contiguous(),
        blur_neighbors=t("blur_neighbors").T.contiguous(), keys=vertex_keys,
        point_batch=torch.zeros(offsets.shape[0], dtype=torch.int64),
        vertex_batch=torch.zeros(h, dtype=torch.int64), vertex_counts=torch.tensor([h]))


def stored_pyramid(lat: dict, num_scales: int) -> LatticePyramid:
    """The reference's own lattice (lattice.npz) in our data structures, batch 1."""
    scales = []
    for s in range(num_scales):
        corr1, corr2 = lat.get(f"s{s}_pc1_corr_indices"), lat.get(f"s{s}_pc2_corr_indices")
        scales.append(LatticeScale(
            scale_factor=float(lat["scales_filter_map"][s, 0]),
            pc1=_stored_cloud(lat, s, "pc1"), pc2=_stored_cloud(lat, s, "pc2"),
            corr_pc1=None if corr1 is None else torch.from_numpy(corr1).T.contiguous(),
            corr_pc2=None if corr2 is None else torch.from_numpy(corr2).permute(2, 0, 1).contiguous()))
    return LatticePyramid(scales, batch_size=1)


def _same_clouds(lat: dict, g: dict) -> bool:
    return np.array_equal(lat["pc1"], g["pc1"][0]) and np.array_equal(lat["pc2"], g["pc2"][0])


def _assert_rel(ours: torch.Tensor, ref: np.ndarray, tol: float, what: str) -> None:
    ref_t = torch.from_numpy(ref).to(ours.dtype)
    err = (ours.detach() - ref_t).abs().max().item()
    scale = ref_t.abs().max().item()
    assert err <= tol * max(scale, 1e-12), f"{what}: max |diff| {err:.3g} > {tol} x max |ref| {scale:.3g}"


def _reference_lattice(cfg, pc1: torch.Tensor, pc2: torch.Tensor, num_scales=None) -> LatticePyramid:
    return build_lattice(pc1, pc2, lattice_scales(cfg), mode="reference", num_scales=num_scales)


def _w8():
    return load_model_config("w8", lattice_mode="reference")


def _activation_divergences(net: torch.nn.Module, names: dict[str, str], g: dict, run) -> list[str]:
    """Run ``run()`` with hooks on our modules and compare every reference ``act/<module>.<call>/chsum``."""
    point_counts = {g["pc1"].shape[2], g["pc2"].shape[2]}
    outputs: dict[str, list[torch.Tensor]] = {}
    hooks = [net.get_submodule(ours).register_forward_hook(
        lambda _m, _i, out, ref=ref: outputs.setdefault(ref, []).append(out.detach()))
        for ref, ours in names.items()]
    try:
        run()
    finally:
        for h in hooks:
            h.remove()
    bad = []
    for key in sorted(k for k in g if k.startswith("act/") and k.endswith("/chsum")):
        module, call = key[4:-6].rsplit(".", 1)
        got = outputs.get(module, [])
        if int(call) >= len(got):
            bad.append(f"{module}.{call}: not called")
            continue
        ours = got[int(call)]
        if tuple(g[key[:-6] + "/shape"]) != (1, ours.shape[1], ours.shape[0]):
            bad.append(f"{module}.{call}: shape {tuple(ours.shape)} vs reference {tuple(g[key[:-6] + '/shape'])}")
            continue
        chsum, ref = ours.double().sum(0).numpy(), g[key]
        scale = max(np.abs(ref).max(), 1e-6)
        if np.abs(chsum - ref).max() > 1e-4 * scale:
            bad.append(f"{module}.{call}: channel sums differ by {np.abs(chsum - ref).max():.3g} (scale {scale:.3g})")
        # Rows over input points are in the same order as the reference's columns; rows over
        # lattice vertices may be numbered differently, so only their channel sums are compared.
        elif ours.shape[0] in point_counts:
            ref_head = g[key[:-6] + "/head"]
            head = ours[:ref_head.shape[1]].T.numpy()
            err = np.abs(head - ref_head).max()
            if err > 1e-5 * max(np.abs(ref_head).max(), 1e-6):
                bad.append(f"{module}.{call}: first columns differ by {err:.3g}")
    return bad


# --- HPLFlowNet -------------------------------------------------------------------------------

def _hplflownet(g: dict) -> HPLFlowNet:
    net = HPLFlowNet(_w8().flow).eval()
    load_reference_flow(net, _state_dict(g))
    return net


def test_hplflownet_w8_flow_on_stored_lattice(load_golden, lattice_golden):
    g = load_golden("hplflownet_w8.npz")
    if not _same_clouds(lattice_golden, g):
        pytest.skip("hplflownet_w8.npz and lattice.npz hold different clouds")
    net = _hplflownet(g)
    with torch.no_grad():
        flow = net(_cloud(g["pc1"])[0], _cloud(g["pc2"])[0], stored_pyramid(lattice_golden, len(net.widths.scales)))
    _assert_rel(flow, g["flow"][0].T, 1e-5, "flow")


def test_hplflownet_w8_flow(load_golden):
    g = load_golden("hplflownet_w8.npz")
    net = _hplflownet(g)
    pc1, pc2 = _cloud(g["pc1"]), _cloud(g["pc2"])
    pyramid = _reference_lattice(_w8(), pc1, pc2)
    with torch.no_grad():
        flow = net(pc1[0], pc2[0], pyramid)
    _assert_rel(flow, g["flow"][0].T, 1e-5, "flow")


def test_hplflownet_w8_activations(load_golden):
    g = load_golden("hplflownet_w8.npz")
    net = _hplflownet(g)
    pc1, pc2 = _cloud(g["pc1"]), _cloud(g["pc2"])
    pyramid = _reference_lattice(_w8(), pc1, pc2)
    names = flow_reference_modules(net.widths)
    with torch.no_grad():
        bad = _activation_divergences(net, names, g, lambda: net(pc1[0], pc2[0], pyramid))
    assert not bad, "first divergences: " + "; ".join(bad[:5])


# --- PoseNet ----------------------------------------------------------------------------------

def _posenet(g: dict) -> PoseNet:
    net = PoseNet(_w8().pose).eval()
    load_reference_pose(net, _state_dict(g))
    return net


def test_posenet_w8_pose(load_golden):
    g = load_golden("posenet_w8.npz")
    net = _posenet(g)
    pc1, pc2 = _cloud(g["pc1"]), _cloud(g["pc2"])
    pyramid = _reference_lattice(_w8(), pc1, pc2, num_scales=net.num_scales)
    assert len(pyramid) == net.num_scales
    with torch.no_grad():
        translation, euler, pooled = net(pc1[0], pc2[0], pyramid)
    _assert_rel(pooled, g["regressor_input"][:, :, 0], 1e-5, "regressor_input")
    _assert_rel(translation, g["translation"], 1e-5, "translation")
    _assert_rel(euler, g["euler"], 1e-5, "euler")


def test_posenet_w8_activations(load_golden):
    g = load_golden("posenet_w8.npz")
    net = _posenet(g)
    pc1, pc2 = _cloud(g["pc1"]), _cloud(g["pc2"])
    pyramid = _reference_lattice(_w8(), pc1, pc2, num_scales=net.num_scales)
    names = {k: v for k, v in pose_reference_modules(net.widths).items() if not k.startswith("pose_regressor")}
    with torch.no_grad():
        bad = _activation_divergences(net, names, g, lambda: net(pc1[0], pc2[0], pyramid))
    assert not bad, "first divergences: " + "; ".join(bad[:5])


# --- EgoFlow model, K pose iterations -----------------------------------------------------------

def _egoflow(g: dict) -> EgoFlowNet:
    model = EgoFlowNet(_w8()).eval()
    load_reference_model(model, _state_dict(g), "egoflow golden state dict")
    return model


def _iterations(g: dict) -> int:
    return len({k.split("/")[0] for k in g if k.startswith("iter") and k.endswith("/pose_euler")})


def _assert_norm_rel(ours: torch.Tensor, ref: np.ndarray, tol: float, what: str) -> None:
    diff = np.linalg.norm(ours.detach().numpy() - ref) / max(np.linalg.norm(ref), 1e-12)
    assert diff <= tol, f"{what}: relative error {diff:.3g} > {tol}"


def test_egoflow_w8_k2(load_golden):
    g = load_golden("egoflow_w8_k2.npz")
    k = _iterations(g)
    model = _egoflow(g)
    with torch.no_grad():
        out = model(_cloud(g["pc1"]), _cloud(g["pc2"]), iters=k)
    # The regenerated lattices first: with a different topology nothing below is comparable.
    for i in range(k):
        expected = [tuple(r) for r in g[f"iter{i}/regen_hash_cnt"].tolist()]
        assert out.lattice_sizes[i] == expected, f"iteration {i}: lattice sizes {out.lattice_sizes[i]} != {expected}"
    for i in range(k):
        _assert_rel(out.iteration_translation[i], g[f"iter{i}/pose_translation"], 1e-4, f"iter{i} translation")
        _assert_rel(out.iteration_euler[i], g[f"iter{i}/pose_euler"], 1e-4, f"iter{i} euler")
    _assert_rel(out.euler, g["ref_rot"], 1e-4, "ref_rot")
    _assert_rel(out.translation, g["ref_trans"], 1e-4, "ref_trans")
    moved = _cloud(g["pc1"]) + out.flow - out.flow_nonrigid
    _assert_rel(moved[0], g[f"iter{k - 1}/pc1_cm"][0].T, 1e-6, "final warped pc1")
    # Flows: the refinement feeds float32 rounding of the poses into the regenerated lattice's
    # features (the reference itself moves sf_nr by 7e-6 between 1 and 2 threads), so the
    # non-rigid flow is compared as a whole (norm-relative) and point by point more loosely.
    _assert_norm_rel(out.flow[0], g["sf_total"][0].T, 1e-4, "sf_total")
    _assert_norm_rel(out.flow_nonrigid[0], g["sf_nr"][0].T, 1e-4, "sf_nr")
    _assert_rel(out.flow_nonrigid[0], g["sf_nr"][0].T, 5e-4, "sf_nr (pointwise)")


def test_egoflow_w8_k2_nonrigid_branch_on_reference_warped_cloud(load_golden):
    """The non-rigid branch alone, fed the reference's own final warped cloud: layer-level agreement."""
    g = load_golden("egoflow_w8_k2.npz")
    model = _egoflow(g)
    moved, pc2 = _cloud(g[f"iter{_iterations(g) - 1}/pc1_cm"]), _cloud(g["pc2"])
    pyramid = _reference_lattice(model.config, moved, pc2)
    expected = [tuple(r) for r in g[f"iter{_iterations(g) - 1}/regen_hash_cnt"].tolist()]
    assert [(s.pc1.num_vertices, s.pc2.num_vertices) for s in pyramid.scales] == expected
    with torch.no_grad():
        nonrigid = model.flow_net(moved[0], pc2[0], pyramid)
    _assert_rel(nonrigid, g["sf_nr"][0].T, 1e-5, "sf_nr")


# ====================================================================================================
# metrics.npz: the evaluation metrics
# ====================================================================================================

FT3D_PROJ = torch.tensor([[1050.0, 0.0, 479.5, 0.0], [0.0, 1050.0, 269.5, 0.0], [0.0, 0.0, 1.0, 0.0]],
                         dtype=torch.float64)


def _cases(golden):
    return sorted({k.split("/")[0] for k in golden if k.startswith("case")})


def test_metrics_3d_and_2d_cases(load_golden):
    golden = load_golden("metrics.npz")
    cases = _cases(golden)
    assert cases, "metrics.npz has no case*/ entries"
    for case in cases:
        g = {k.split("/", 1)[1]: torch.from_numpy(v) for k, v in golden.items() if k.startswith(case + "/")}
        m3 = metrics.scene_flow_3d(g["sf_pred"], g["sf_gt"])
        assert m3["EPE3D"].item() == pytest.approx(float(g["EPE3D"]), rel=1e-6)
        assert m3["Acc3D_strict"].item() == pytest.approx(float(g["acc3d_strict"]), abs=1e-12)
        assert m3["Acc3D_relax"].item() == pytest.approx(float(g["acc3d_relax"]), abs=1e-12)
        assert m3["Outliers3D"].item() == pytest.approx(float(g["outlier"]), abs=1e-12)
        torch.testing.assert_close(torch.linalg.vector_norm(g["sf_gt"] - g["sf_pred"], dim=-1), g["l2_norm"])

        # The reference projects predicted_pc2 = pc1 + sf_pred; our optical_flow does the same from pc1 and a flow.
        flow_pred = metrics.optical_flow(g["pc1"], g["sf_pred"], FT3D_PROJ)
        flow_gt = metrics.optical_flow(g["pc1"], g["sf_gt"], FT3D_PROJ)
        torch.testing.assert_close(flow_pred, g["flow_pred"], rtol=1e-4, atol=2e-3)
        torch.testing.assert_close(flow_gt, g["flow_gt"], rtol=1e-4, atol=2e-3)
        m2 = metrics.optical_flow_2d(g["flow_pred"], g["flow_gt"])
        assert m2["EPE2D"].item() == pytest.approx(float(g["EPE2D"]), rel=1e-6)
        assert m2["Acc2D"].item() == pytest.approx(float(g["acc2d"]), abs=1e-12)
        ours = metrics.optical_flow_2d(flow_pred, flow_gt)
        assert ours["EPE2D"].item() == pytest.approx(float(g["EPE2D"]), rel=1e-4)


def test_metrics_rotation_and_translation(load_golden):
    golden = load_golden("metrics.npz")
    r_pred = geometry.euler_to_matrix(torch.from_numpy(golden["rot/euler_pred"]).double())
    r_gt = geometry.euler_to_matrix(torch.from_numpy(golden["rot/euler_gt"]).double())
    np.testing.assert_allclose(metrics.rotation_error_deg(r_pred, r_gt).numpy(), golden["rot/rot_err_deg"],
                               rtol=1e-6, atol=1e-6)
    same = geometry.euler_to_matrix(torch.from_numpy(golden["rot/identical_euler"]).double())
    assert metrics.rotation_error_deg(same, same).item() == pytest.approx(float(golden["rot/identical_rot_err_deg"]),
                                                                          abs=1e-5)
    t_err = metrics.translation_error(torch.from_numpy(golden["trans/t_pred"]), torch.from_numpy(golden["trans/t_gt"]))
    np.testing.assert_allclose(t_err.numpy(), golden["trans/t_err"], rtol=1e-6)


def test_metrics_accumulator_means_over_pairs():
    acc = metrics.MetricAccumulator()
    acc.add({"EPE3D": 1.0, "ROE": 2.0})
    acc.add({"EPE3D": 3.0})
    assert acc.means() == {"EPE3D": 2.0, "ROE": 2.0}
    with pytest.raises(ValueError, match="EPE3D"):
        acc.add({"EPE3D": float("nan")})
