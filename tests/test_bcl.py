"""BCL layers against plain loop / reference-layout implementations, gradchecks, chunking, batching."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch.autograd import gradcheck
from torch.func import functional_call

from egoflow.lattice.types import CloudLattice, LatticeScale
from egoflow.layers.bcl import DownBCL, UpBCL
from egoflow.layers.corr import CorrBCL
from egoflow.layers.lattice_ops import blur, slice_features, splat
from egoflow.layers.published_weights import ReferenceStateDictError, reference_widths

from random_lattices import TAPS, random_cloud, random_scale, random_table

SLOPE = 0.1


# ---------------------------------------------------------------- random weights in the reference layout

def reference_stack(prefix: str, in_channels: int, widths: list[int], gen: torch.Generator, *,
                    conv3d: bool = False, activate_last: bool = False) -> dict[str, torch.Tensor]:
    """A random state dict in the reference layout (names and shapes per hplflownet_state_dict_keys.txt)."""
    sd = {}
    for i, width in enumerate(widths):
        activated = i < len(widths) - 1 or activate_last
        name = f"{prefix}.{i}.composed_module.0" if activated else f"{prefix}.{i}"
        fan_in = in_channels if i else in_channels * TAPS
        spatial = ((1, TAPS, 1) if conv3d else (TAPS, 1)) if i == 0 else ((1, 1, 1) if conv3d else (1, 1))
        sd[f"{name}.weight"] = torch.randn((width, in_channels) + spatial, generator=gen, dtype=torch.float64) / fan_in ** 0.5
        sd[f"{name}.bias"] = torch.randn(width, generator=gen, dtype=torch.float64) * 0.1
        in_channels = width
    return sd


def move(sd: dict[str, torch.Tensor], device: str) -> dict[str, torch.Tensor]:
    return {k: v.to(device) for k, v in sd.items()}


# ---------------------------------------------------------------- plain references

def loop_splat(features, barycentric, offsets, vertices, normalize=True):
    out = torch.zeros(vertices, features.shape[1], dtype=features.dtype)
    density = torch.zeros(vertices, dtype=features.dtype)
    for p in range(features.shape[0]):
        for k in range(offsets.shape[1]):
            out[offsets[p, k]] += barycentric[p, k] * features[p]
            density[offsets[p, k]] += barycentric[p, k]
    return out / (density[:, None] + 1e-5) if normalize else out


def loop_blur(table, neighbors, weight, bias):
    out = torch.zeros(neighbors.shape[0], weight.shape[2], dtype=table.dtype)
    for h in range(neighbors.shape[0]):
        out[h] = bias
        for t in range(neighbors.shape[1]):
            if neighbors[h, t] >= 0:
                out[h] += table[neighbors[h, t]] @ weight[t]
    return out


def loop_slice(table, barycentric, offsets):
    out = torch.zeros(barycentric.shape[0], table.shape[1], dtype=table.dtype)
    for p in range(barycentric.shape[0]):
        for k in range(offsets.shape[1]):
            out[p] += barycentric[p, k] * table[offsets[p, k]]
    return out


def conv_stack(x, sd, prefix, conv):
    """Reference-layout convs in order, LeakyReLU after the activated (composed_module) ones."""
    for i in range(len(reference_widths(sd, prefix))):
        activated = f"{prefix}.{i}.composed_module.0.weight" in sd
        name = f"{prefix}.{i}.composed_module.0" if activated else f"{prefix}.{i}"
        x = conv(x, sd[f"{name}.weight"], sd[f"{name}.bias"])
        if activated:
            x = F.leaky_relu(x, SLOPE)
    return x


def zero_column(table_cf):
    """Channels-first table with the reference's zero column in front (index shift by one)."""
    return torch.cat([table_cf.new_zeros(table_cf.shape[0], 1), table_cf], dim=1)


def reference_blur(table, neighbors, sd):
    """As the reference: gather into (1, C, T, H), Conv2d with (T, 1) kernels, then 1x1 convs."""
    gathered = zero_column(table.T)[:, neighbors.T + 1][None]
    return conv_stack(gathered, sd, "blur_conv", F.conv2d)[0, :, 0].T


def reference_correlation(feat1, feat2, scale, sd, prev=None):
    table1 = feat1.T
    if prev is not None:
        splatted = loop_splat(prev.cpu(), scale.pc1.barycentric.cpu(), scale.pc1.offsets.cpu(), feat1.shape[0])
        table1 = torch.cat([splatted.to(feat1.device).T, table1], dim=0)
    first = zero_column(table1)[:, scale.corr_pc1.T + 1]                       # (C1, J, H1)
    second = zero_column(feat2.T)[:, scale.corr_pc2.permute(1, 2, 0) + 1]      # (C, I, J, H1)
    first = first[:, None].expand(-1, second.shape[1], -1, -1)
    stacked = torch.cat([first, second], dim=0)[None]                          # (1, C1+C, I, J, H1)
    patch = conv_stack(stacked, sd, "corr_conv", F.conv3d)[:, :, :, 0]        # (1, c, I, H1)
    return conv_stack(patch, sd, "blur_conv", F.conv2d)[0, :, 0].T


# ---------------------------------------------------------------- ops against loops

@pytest.mark.parametrize("normalize", [True, False])
def test_splat_matches_loop(device, normalize):
    gen = torch.Generator().manual_seed(1)
    cloud = random_cloud(11, 7, gen, device)
    features = torch.randn(11, 3, generator=gen, dtype=torch.float64).to(device)
    ours = splat(features, cloud.barycentric, cloud.offsets, 7, normalize=normalize)
    expected = loop_splat(features.cpu(), cloud.barycentric.cpu(), cloud.offsets.cpu(), 7, normalize)
    torch.testing.assert_close(ours.cpu(), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("method", ["dense", "by_tap", "auto"])
def test_blur_matches_loop(device, method):
    gen = torch.Generator().manual_seed(2)
    table = torch.randn(9, 4, generator=gen, dtype=torch.float64)
    neighbors = random_table(6, TAPS, 9, gen)  # outputs may differ from sources (up/down tables)
    neighbors[2, 0] = -1                       # a row whose own tap is absent too
    weight = torch.randn(TAPS, 4, 5, generator=gen, dtype=torch.float64)
    bias = torch.randn(5, generator=gen, dtype=torch.float64)
    ours = blur(table.to(device), neighbors.to(device), weight.to(device), bias.to(device), method=method)
    torch.testing.assert_close(ours.cpu(), loop_blur(table, neighbors, weight, bias), rtol=1e-12, atol=1e-12)


def test_blur_rejects_mismatched_weight():
    with pytest.raises(ValueError, match="does not fit"):
        blur(torch.zeros(4, 3), torch.zeros(4, TAPS, dtype=torch.int64), torch.zeros(TAPS, 2, 5))


def test_slice_matches_loop(device):
    gen = torch.Generator().manual_seed(3)
    cloud = random_cloud(10, 6, gen, device)
    table = torch.randn(6, 3, generator=gen, dtype=torch.float64)
    ours = slice_features(table.to(device), cloud.barycentric, cloud.offsets)
    expected = loop_slice(table, cloud.barycentric.cpu(), cloud.offsets.cpu())
    torch.testing.assert_close(ours.cpu(), expected, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------- modules against the reference layout

def down_layer(in_channels, widths, gen, device, **kwargs):
    sd = reference_stack("blur_conv", in_channels, widths, gen)
    sd["feat_indices"] = torch.arange(in_channels)
    layer = DownBCL(in_channels, widths, **kwargs).double()
    layer.load_reference_state_dict(sd)
    return layer.to(device), move(sd, device)


def up_layer(in_channels, widths, gen, device, **kwargs):
    sd = reference_stack("blur_conv", in_channels, widths, gen)
    sd |= {"feat_indices": torch.arange(in_channels), "out_indices": torch.arange(widths[-1]),
           "bias": torch.randn(widths[-1], generator=gen, dtype=torch.float64)}
    layer = UpBCL(in_channels, widths, **kwargs).double()
    layer.load_reference_state_dict(sd)
    return layer.to(device), move(sd, device)


def corr_layer(feat, prev, corr_widths, out_widths, gen, device, **kwargs):
    sd = reference_stack("corr_conv", prev + 2 * feat, corr_widths, gen, conv3d=True, activate_last=True)
    sd |= reference_stack("blur_conv", corr_widths[-1], out_widths, gen)
    sd |= {"feat_indices": torch.arange(feat), "out_indices": torch.arange(out_widths[-1])}
    if prev:
        sd["feat1_indices"] = torch.arange(prev + feat)
    layer = CorrBCL(feat, prev, corr_widths, out_widths, **kwargs).double()
    layer.load_reference_state_dict(sd)
    return layer.to(device), move(sd, device)


@pytest.mark.parametrize("widths", [[5], [5, 4], [6, 5, 4]])
def test_down_bcl_matches_reference_layout(device, widths):
    gen = torch.Generator().manual_seed(4)
    cloud = random_cloud(13, 8, gen, device)
    features = torch.randn(13, 3, generator=gen, dtype=torch.float64).to(device)
    layer, sd = down_layer(3, widths, gen, device)
    splatted = loop_splat(features.cpu(), cloud.barycentric.cpu(), cloud.offsets.cpu(), 8).to(device)
    expected = reference_blur(splatted, cloud.blur_neighbors, sd)
    torch.testing.assert_close(layer(features, cloud), expected, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("points", [5, 20])  # fewer points than vertices takes the slice-first path
@pytest.mark.parametrize("widths", [[5], [5, 4], [6, 5, 4]])
def test_up_bcl_matches_reference_layout(device, points, widths):
    gen = torch.Generator().manual_seed(5)
    cloud = random_cloud(points, 9, gen, device)
    table = torch.randn(9, 3, generator=gen, dtype=torch.float64).to(device)
    layer, sd = up_layer(3, widths, gen, device)
    blurred = reference_blur(table, cloud.blur_neighbors, sd)
    expected = loop_slice(blurred.cpu(), cloud.barycentric.cpu(), cloud.offsets.cpu()).to(device) + sd["bias"]
    torch.testing.assert_close(layer(table, cloud), expected, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("prev", [0, 2])
def test_corr_bcl_matches_reference_layout(device, prev):
    gen = torch.Generator().manual_seed(6)
    scale = random_scale(10, 7, 8, gen, device)
    feat1 = torch.randn(7, 3, generator=gen, dtype=torch.float64).to(device)
    feat2 = torch.randn(8, 3, generator=gen, dtype=torch.float64).to(device)
    previous = torch.randn(10, prev, generator=gen, dtype=torch.float64).to(device) if prev else None
    layer, sd = corr_layer(3, prev, [4, 3], [5, 2], gen, device)
    expected = reference_correlation(feat1, feat2, scale, sd, previous)
    torch.testing.assert_close(layer(feat1, feat2, scale, previous), expected, rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------- gradients (float64)

def test_gradcheck_ops(device):
    gen = torch.Generator().manual_seed(7)
    cloud = random_cloud(6, 4, gen, device)
    bary = cloud.barycentric.clone().requires_grad_()
    features = torch.randn(6, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    table = torch.randn(4, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    weight = torch.randn(TAPS, 2, 3, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    bias = torch.randn(3, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    assert gradcheck(lambda f, b: splat(f, b, cloud.offsets, 4), (features, bary))
    assert gradcheck(lambda t, b: slice_features(t, b, cloud.offsets), (table, bary))
    for method in ("dense", "by_tap"):
        assert gradcheck(lambda t, w, b: blur(t, cloud.blur_neighbors, w, b, method=method), (table, weight, bias))


def gradcheck_module(layer, inputs: tuple, call) -> bool:
    """gradcheck w.r.t. the given inputs and every parameter of the layer."""
    names = [n for n, _ in layer.named_parameters()]
    params = tuple(p.detach().clone().requires_grad_() for p in layer.parameters())

    def run(*args):
        values = dict(zip(names, args[len(inputs):]))
        return call(lambda *a: functional_call(layer, values, a), *args[: len(inputs)])
    return gradcheck(run, inputs + params)


def test_gradcheck_down_bcl(device):
    gen = torch.Generator().manual_seed(8)
    cloud = random_cloud(7, 5, gen, device)
    layer, _ = down_layer(2, [3, 2], gen, device)
    features = torch.randn(7, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    bary = cloud.barycentric.clone().requires_grad_()

    def call(forward, f, b):
        return forward(f, CloudLattice(**{**cloud.__dict__, "barycentric": b}))
    assert gradcheck_module(layer, (features, bary), call)


@pytest.mark.parametrize("points", [3, 8])
def test_gradcheck_up_bcl(device, points):
    gen = torch.Generator().manual_seed(9)
    cloud = random_cloud(points, 5, gen, device)
    layer, _ = up_layer(2, [3, 2], gen, device)
    table = torch.randn(5, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    bary = cloud.barycentric.clone().requires_grad_()

    def call(forward, t, b):
        return forward(t, CloudLattice(**{**cloud.__dict__, "barycentric": b}))
    assert gradcheck_module(layer, (table, bary), call)


def test_gradcheck_corr_bcl(device):
    gen = torch.Generator().manual_seed(10)
    scale = random_scale(6, 4, 5, gen, device)
    layer, _ = corr_layer(2, 2, [2, 2], [3, 2], gen, device)
    feat1 = torch.randn(4, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    feat2 = torch.randn(5, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    prev = torch.randn(6, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    assert gradcheck_module(layer, (feat1, feat2, prev), lambda forward, a, b, p: forward(a, b, scale, p))


# ---------------------------------------------------------------- chunking and batching

@pytest.mark.parametrize("method", ["dense", "by_tap"])
def test_blur_chunked_equals_unchunked(device, method):
    gen = torch.Generator().manual_seed(11)
    table = torch.randn(40, 6, generator=gen, dtype=torch.float64).to(device)
    neighbors = random_table(40, TAPS, 40, gen).to(device)
    weight = torch.randn(TAPS, 6, 4, generator=gen, dtype=torch.float64).to(device)
    whole = blur(table, neighbors, weight, method=method)
    torch.testing.assert_close(blur(table, neighbors, weight, chunk_size=7, method=method), whole,
                               rtol=1e-13, atol=1e-13)


def test_modules_chunked_equal_unchunked(device):
    gen = torch.Generator().manual_seed(12)
    cloud = random_cloud(30, 20, gen, device)
    features = torch.randn(30, 3, generator=gen, dtype=torch.float64).to(device)
    table = torch.randn(20, 3, generator=gen, dtype=torch.float64).to(device)
    down, _ = down_layer(3, [4, 3], gen, device)
    up, _ = up_layer(3, [4, 3], gen, device)
    expected_down, expected_up = down(features, cloud), up(table, cloud)
    down.chunk_size = up.chunk_size = 6
    torch.testing.assert_close(down(features, cloud), expected_down, rtol=1e-13, atol=1e-13)
    torch.testing.assert_close(up(table, cloud), expected_up, rtol=1e-13, atol=1e-13)

    scale = random_scale(15, 11, 9, gen, device)
    feat1 = torch.randn(11, 3, generator=gen, dtype=torch.float64).to(device)
    feat2 = torch.randn(9, 3, generator=gen, dtype=torch.float64).to(device)
    prev = torch.randn(15, 2, generator=gen, dtype=torch.float64).to(device)
    corr, _ = corr_layer(3, 2, [4, 3], [3, 2], gen, device)
    expected = corr(feat1, feat2, scale, prev)
    corr.chunk_size = 4
    torch.testing.assert_close(corr(feat1, feat2, scale, prev), expected, rtol=1e-13, atol=1e-13)


def shifted(table: torch.Tensor, by: int) -> torch.Tensor:
    return torch.where(table >= 0, table + by, table)


def concat_clouds(a: CloudLattice, b: CloudLattice) -> CloudLattice:
    """Batch of two: points and vertices concatenated, b's indices offset by a's vertex count."""
    h = a.num_vertices
    return CloudLattice(
        barycentric=torch.cat([a.barycentric, b.barycentric]), offsets=torch.cat([a.offsets, b.offsets + h]),
        el_minus_gr=torch.cat([a.el_minus_gr, b.el_minus_gr]),
        blur_neighbors=torch.cat([a.blur_neighbors, shifted(b.blur_neighbors, h)]),
        keys=torch.cat([a.keys, b.keys]),
        point_batch=torch.cat([a.point_batch, b.point_batch + 1]),
        vertex_batch=torch.cat([a.vertex_batch, b.vertex_batch + 1]),
        vertex_counts=torch.cat([a.vertex_counts, b.vertex_counts]))


def test_batch_of_two_equals_separate_calls(device):
    gen = torch.Generator().manual_seed(13)
    a, b = random_cloud(9, 6, gen, device), random_cloud(14, 8, gen, device)
    both = concat_clouds(a, b)
    down, _ = down_layer(3, [4, 3], gen, device)
    up, _ = up_layer(3, [4, 3], gen, device)
    fa, fb = (torch.randn(n, 3, generator=gen, dtype=torch.float64).to(device) for n in (9, 14))
    ta, tb = (torch.randn(n, 3, generator=gen, dtype=torch.float64).to(device) for n in (6, 8))
    torch.testing.assert_close(down(torch.cat([fa, fb]), both), torch.cat([down(fa, a), down(fb, b)]))
    torch.testing.assert_close(up(torch.cat([ta, tb]), both), torch.cat([up(ta, a), up(tb, b)]))

    sa, sb = random_scale(10, 7, 6, gen, device), random_scale(8, 5, 9, gen, device)
    scale = LatticeScale(
        scale_factor=1.0, pc1=concat_clouds(sa.pc1, sb.pc1), pc2=concat_clouds(sa.pc2, sb.pc2),
        corr_pc1=torch.cat([sa.corr_pc1, shifted(sb.corr_pc1, 7)]),
        corr_pc2=torch.cat([sa.corr_pc2, shifted(sb.corr_pc2, 6)]))
    corr, _ = corr_layer(3, 2, [4, 3], [3, 2], gen, device)
    f1a, f1b, f2a, f2b = (torch.randn(n, 3, generator=gen, dtype=torch.float64).to(device) for n in (7, 5, 6, 9))
    pa, pb = (torch.randn(n, 2, generator=gen, dtype=torch.float64).to(device) for n in (10, 8))
    torch.testing.assert_close(
        corr(torch.cat([f1a, f1b]), torch.cat([f2a, f2b]), scale, torch.cat([pa, pb])),
        torch.cat([corr(f1a, f2a, sa, pa), corr(f1b, f2b, sb, pb)]))


# ---------------------------------------------------------------- reference state-dict errors

def test_reference_state_dict_errors_list_every_problem():
    gen = torch.Generator().manual_seed(14)
    sd = reference_stack("blur_conv", 3, [4, 2], gen)
    sd |= {"feat_indices": torch.arange(3), "out_indices": torch.arange(2), "bias": torch.zeros(2)}
    del sd["blur_conv.1.bias"]
    sd["blur_conv.0.composed_module.0.weight"] = torch.zeros(4, 3, 7, 1)
    sd["extra"] = torch.zeros(1)
    layer = UpBCL(3, [4, 2])
    with pytest.raises(ReferenceStateDictError) as err:
        layer.load_reference_state_dict(sd)
    assert err.value.missing == ["blur_conv.1.bias"] and err.value.unexpected == ["extra"]
    assert "blur_conv.0.composed_module.0.weight (4, 3, 7, 1)" in str(err.value)
    sd["blur_conv.0.composed_module.0.weight"] = torch.zeros(4, 3, TAPS, 1)
    layer.load_reference_state_dict(sd, strict=False)  # tolerates missing / unexpected, not mis-shaped


def test_corr_bcl_needs_correlation_tables():
    gen = torch.Generator().manual_seed(15)
    scale = random_scale(4, 3, 3, gen, "cpu")
    scale.corr_pc1 = None
    with pytest.raises(ValueError, match="no correlation tables"):
        CorrBCL(2, 0, [2], [2])(torch.zeros(3, 2), torch.zeros(3, 2), scale)
