"""The BCL layers against bcl.npz (outputs of the reference layers, given their weights and inputs).

Every shape comes from the file, so a held-out golden set with other sizes and weights works too.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egoflow.lattice.types import CloudLattice, LatticeScale
from egoflow.layers import CorrBCL, DownBCL, UpBCL, reference_widths, splat
from tests.conftest import load_golden

TOLERANCE = 1e-5


@pytest.fixture(scope="module")
def golden() -> dict:
    return load_golden("bcl.npz")


def channels_last(array: np.ndarray, device: str) -> torch.Tensor:
    """Golden ``(1, C, N)`` -> ``(N, C)``; ``(1, I, J, H)`` -> ``(H, I, J)``."""
    tensor = torch.from_numpy(array[0])
    return tensor.permute(tensor.dim() - 1, *range(tensor.dim() - 1)).contiguous().to(device)


def state_dict(golden: dict, layer: str) -> dict[str, torch.Tensor]:
    prefix = f"{layer}/sd/"
    return {k[len(prefix):]: torch.from_numpy(v) for k, v in golden.items() if k.startswith(prefix)}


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


def test_bcl_splat_s0(golden, device):
    features = channels_last(golden["splat_s0/pc1/features"], device)
    barycentric = channels_last(golden["splat_s0/pc1/in_barycentric"], device)
    offsets = channels_last(golden["splat_s0/pc1/in_lattice_offset"], device)
    neighbors = channels_last(golden["splat_s0/pc1/blur_neighbors"], device)
    sd = state_dict(golden, "splat_s0")
    lattice = cloud(barycentric, offsets, neighbors.shape[0], neighbors)

    splatted = splat(features, barycentric, offsets, lattice.num_vertices)
    assert relative_error(splatted, golden["splat_s0/pc1/splatted"][0].T) < TOLERANCE

    layer = DownBCL(features.shape[1], reference_widths(sd, "blur_conv"), taps=neighbors.shape[1])
    layer.load_reference_state_dict(sd)
    out = layer.to(device)(features, lattice)
    assert out.shape == golden["splat_s0/pc1/out"][0].T.shape
    assert relative_error(out, golden["splat_s0/pc1/out"][0].T) < TOLERANCE


def test_bcl_slice_s1(golden, device):
    table = channels_last(golden["slice_s1/features"], device)
    neighbors = channels_last(golden["slice_s1/blur_neighbors"], device)
    barycentric = channels_last(golden["slice_s1/out_barycentric"], device)
    offsets = channels_last(golden["slice_s1/out_lattice_offset"], device)
    sd = state_dict(golden, "slice_s1")
    layer = UpBCL(table.shape[1], reference_widths(sd, "blur_conv"), taps=neighbors.shape[1])
    layer.load_reference_state_dict(sd)
    layer = layer.to(device)
    lattice = cloud(barycentric, offsets, neighbors.shape[0], neighbors)

    blurred = layer.blur(table, neighbors)
    head = golden["slice_s1/blurred_head"][0]
    assert relative_error(blurred[: head.shape[1]], head.T) < TOLERANCE
    assert channel_sum_error(blurred, golden["slice_s1/blurred_chsum"]) < TOLERANCE

    out = layer(table, lattice)
    assert out.shape == golden["slice_s1/out"][0].T.shape
    assert relative_error(out, golden["slice_s1/out"][0].T) < TOLERANCE


def correlation_inputs(golden: dict, layer: str, device: str):
    feat1 = channels_last(golden[f"{layer}/feat1"], device)
    feat2 = channels_last(golden[f"{layer}/feat2"], device)
    corr_pc1 = channels_last(golden[f"{layer}/pc1_corr_indices"], device)
    corr_pc2 = channels_last(golden[f"{layer}/pc2_corr_indices"], device)
    prev = None
    if f"{layer}/prev_corr_feat" in golden:
        prev = channels_last(golden[f"{layer}/prev_corr_feat"], device)
        barycentric = channels_last(golden[f"{layer}/barycentric1"], device)
        offsets = channels_last(golden[f"{layer}/lattice_offset1"], device)
    else:  # no previous correlation: the pc1 point tables are not read
        barycentric = torch.zeros((0, 4), device=device)
        offsets = torch.zeros((0, 4), dtype=torch.int64, device=device)
    scale = LatticeScale(
        scale_factor=0.0,
        pc1=cloud(barycentric, offsets, feat1.shape[0]),
        pc2=cloud(torch.zeros((0, 4), device=device), torch.zeros((0, 4), dtype=torch.int64, device=device),
                  feat2.shape[0]),
        corr_pc1=corr_pc1, corr_pc2=corr_pc2)
    sd = state_dict(golden, layer)
    module = CorrBCL(feat1.shape[1], 0 if prev is None else prev.shape[1],
                     reference_widths(sd, "corr_conv"), reference_widths(sd, "blur_conv"),
                     patch_taps=corr_pc2.shape[2], displacement_taps=corr_pc2.shape[1])
    module.load_reference_state_dict(sd)
    return module.to(device), feat1, feat2, scale, prev


def test_bcl_corr_s2(golden, device):
    module, feat1, feat2, scale, prev = correlation_inputs(golden, "corr_s2", device)
    patch = module.patch_correlation(feat1, feat2, scale.corr_pc1, scale.corr_pc2)  # (H1, I, C)
    head = golden["corr_s2/patch_corr_head"][0]                                   # (C, I, n)
    assert relative_error(patch[: head.shape[2]].permute(2, 1, 0), head) < TOLERANCE
    assert channel_sum_error(patch.permute(0, 2, 1), golden["corr_s2/patch_corr_chsum"]) < TOLERANCE

    out = module(feat1, feat2, scale, prev)
    assert out.shape == golden["corr_s2/out"][0].T.shape
    assert relative_error(out, golden["corr_s2/out"][0].T) < TOLERANCE


def test_bcl_corr_s3(golden, device):
    module, feat1, feat2, scale, prev = correlation_inputs(golden, "corr_s3", device)
    out = module(feat1, feat2, scale, prev)
    assert out.shape == golden["corr_s3/out"][0].T.shape
    assert relative_error(out, golden["corr_s3/out"][0].T) < TOLERANCE
