"""The fast lattice ops (cached sparse products) against the plain reference kernels: values, gradients,
gradcheck, the transposes they build, their cache, the switch, and a few training steps with each."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from egoflow.lattice.build import build_lattice
from egoflow.lattice.scales import ScaleSpec, ScaleTable
from egoflow.layers.bcl import DownBCL, UpBCL
from egoflow.layers.corr import CorrBCL
from egoflow.layers.lattice_ops import blur, slice_features, splat, choose, naive_ops_selected, use_naive_ops
from egoflow.layers.fast import operators, kernels
from egoflow.layers import lattice_ops_naive

from random_lattices import TAPS, random_cloud, random_scale, random_table

pytestmark = pytest.mark.usefixtures("one_thread")


# ---------------------------------------------------------------- helpers

def both(fn, *inputs):
    """``fn``'s output and the gradients of a fixed random projection of it, fast then reference."""
    results = []
    for reference in (False, True):
        leaves = [x.detach().clone().requires_grad_() for x in inputs]
        with use_naive_ops(reference):
            out = fn(*leaves)
        probe = torch.randn(out.shape, generator=torch.Generator().manual_seed(1), dtype=out.dtype).to(out.device)
        grads = torch.autograd.grad((out * probe).sum(), leaves)
        results.append((out.detach(), grads))
    return results


def assert_same(results, rtol=1e-10, atol=1e-12):
    (fast, fast_grads), (ref, ref_grads) = results
    torch.testing.assert_close(fast, ref, rtol=rtol, atol=atol)
    for a, b in zip(fast_grads, ref_grads):
        torch.testing.assert_close(a, b, rtol=rtol, atol=atol)


def lattice_cloud(device: str, points: int = 60, seed: int = 0):
    """A real lattice (symmetric neighbourhoods) of two small random clouds, float64."""
    gen = torch.Generator().manual_seed(seed)
    pc1 = (torch.rand(2, points, 3, generator=gen, dtype=torch.float64) * 4).to(device)
    pc2 = pc1 + 0.1 * torch.randn(2, points, 3, generator=gen, dtype=torch.float64).to(device)
    table = ScaleTable((ScaleSpec(2.0, 1, 1, 1), ScaleSpec(1.0, 1, 1, 1)))
    return build_lattice(pc1, pc2, table)


# ---------------------------------------------------------------- values and gradients, fast = reference

@pytest.mark.parametrize("normalize", [True, False])
def test_splat_and_slice_match_the_reference(device, normalize):
    gen = torch.Generator().manual_seed(0)
    cloud = random_cloud(30, 12, gen, device)
    features = torch.randn(30, 5, generator=gen, dtype=torch.float64).to(device)
    table = torch.randn(12, 5, generator=gen, dtype=torch.float64).to(device)
    assert_same(both(lambda f: splat(f, cloud.barycentric, cloud.offsets, 12, normalize=normalize), features))
    assert_same(both(lambda t: slice_features(t, cloud.barycentric, cloud.offsets), table))


@pytest.mark.parametrize("method", ["auto", "by_tap", "multiply_first"])
@pytest.mark.parametrize("symmetric", [True, False])
def test_blur_matches_the_reference(device, method, symmetric):
    gen = torch.Generator().manual_seed(1)
    if symmetric:  # a real lattice: the transpose is one scatter
        neighbors = lattice_cloud(device)[0].pc1.blur_neighbors
    else:          # random tables: the transpose is sorted
        neighbors = random_table(25, TAPS, 25, gen).to(device)
    rows = neighbors.shape[0]
    for channels, out_channels in ((3, 4), (70, 64)):  # narrow (multiply first) and wide (by_tap) layers
        table = torch.randn(rows, channels, generator=gen, dtype=torch.float64).to(device)
        weight = torch.randn(TAPS, channels, out_channels, generator=gen, dtype=torch.float64).to(device)
        bias = torch.randn(out_channels, generator=gen, dtype=torch.float64).to(device)
        assert_same(both(lambda t, w, b: blur(t, neighbors, w, b, method=method), table, weight, bias))


def test_blur_between_two_tables_of_different_sizes(device):
    gen = torch.Generator().manual_seed(2)
    neighbors = random_table(9, TAPS, 20, gen, identity_first=False).to(device)  # 9 outputs read 20 sources
    table = torch.randn(20, 3, generator=gen, dtype=torch.float64).to(device)
    weight = torch.randn(TAPS, 3, 2, generator=gen, dtype=torch.float64).to(device)
    assert_same(both(lambda t, w: blur(t, neighbors, w, method="multiply_first"), table, weight))


@pytest.mark.parametrize("prev", [0, 2])
def test_layers_match_the_reference(device, prev):
    gen = torch.Generator().manual_seed(3)
    torch.manual_seed(3)
    scale = random_scale(8, 6, 7, gen, device)
    down = DownBCL(3, [4, 2]).double().to(device)
    up = UpBCL(3, [4, 2]).double().to(device)
    corr = CorrBCL(3, prev, [2, 2], [3, 2]).double().to(device)
    features = torch.randn(8, 3, generator=gen, dtype=torch.float64).to(device)
    table = torch.randn(6, 3, generator=gen, dtype=torch.float64).to(device)
    feat2 = torch.randn(7, 3, generator=gen, dtype=torch.float64).to(device)
    assert_same(both(lambda f: down(f, scale.pc1), features))
    assert_same(both(lambda t: up(t, scale.pc1), table))
    previous = torch.randn(8, prev, generator=gen, dtype=torch.float64).to(device) if prev else None
    if previous is None:
        assert_same(both(lambda a, b: corr(a, b, scale), table, feat2))
    else:
        assert_same(both(lambda a, b, p: corr(a, b, scale, p), table, feat2, previous))


def test_layers_on_a_real_lattice_match_the_reference(device):
    pyramid = lattice_cloud(device, points=80, seed=4)
    torch.manual_seed(4)
    scale = pyramid[1]
    corr = CorrBCL(5, 0, [4], [3]).double().to(device)
    feat1 = torch.randn(scale.pc1.num_vertices, 5, dtype=torch.float64).to(device)
    feat2 = torch.randn(scale.pc2.num_vertices, 5, dtype=torch.float64).to(device)
    assert_same(both(lambda a, b: corr(a, b, scale), feat1, feat2))
    down = DownBCL(5, [6]).double().to(device)
    points = torch.randn(pyramid[0].pc1.num_points, 5, dtype=torch.float64).to(device)
    assert_same(both(lambda f: down(f, pyramid[0].pc1), points))


# ---------------------------------------------------------------- gradcheck of the fast path itself

def test_gradcheck_fast_ops(device):
    gen = torch.Generator().manual_seed(5)
    cloud = random_cloud(6, 4, gen, device)  # barycentric weights are constants here: the fast path
    neighbors = lattice_cloud(device, points=6)[0].pc1.blur_neighbors
    n = neighbors.shape[0]
    features = torch.randn(6, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    table = torch.randn(4, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    lattice_table = torch.randn(n, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    weight = torch.randn(TAPS, 2, 3, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    bias = torch.randn(3, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    assert not naive_ops_selected()
    assert gradcheck(lambda f: splat(f, cloud.barycentric, cloud.offsets, 4), (features,))
    assert gradcheck(lambda t: slice_features(t, cloud.barycentric, cloud.offsets), (table,))
    for method in ("multiply_first", "by_tap"):
        assert gradcheck(lambda t, w, b: blur(t, neighbors, w, b, method=method), (lattice_table, weight, bias))
        assert gradcheck(lambda t, w, b: blur(t, cloud.blur_neighbors, w, b, method=method), (table, weight, bias))
    scale = random_scale(6, 4, 5, gen, device)
    corr = CorrBCL(2, 0, [2], [2]).double().to(device)
    feat2 = torch.randn(5, 2, generator=gen, dtype=torch.float64).to(device).requires_grad_()
    assert gradcheck(lambda a, b: corr(a, b, scale), (table, feat2))


# ---------------------------------------------------------------- the matrices and their cache

def dense_taps(neighbors: torch.Tensor, sources: int) -> torch.Tensor:
    n, taps = neighbors.shape
    dense = torch.zeros(n, sources * taps, dtype=torch.float64)
    for h in range(n):
        for t in range(taps):
            if neighbors[h, t] >= 0:
                dense[h, neighbors[h, t] * taps + t] = 1
    return dense


@pytest.mark.parametrize("kind", ["blur", "correlation", "random"])
def test_tap_matrix_and_its_transpose_are_exact(kind):
    if kind == "blur":
        neighbors = lattice_cloud("cpu", points=20)[0].pc2.blur_neighbors
        sources = neighbors.shape[0]
    elif kind == "correlation":  # the displaced keys' patches, reading pc2's vertices
        scale = lattice_cloud("cpu", points=20)[0]
        neighbors, sources = scale.correlation_patches()[1], scale.pc2.num_vertices
    else:  # a source is the same tap of several rows
        neighbors = random_table(11, TAPS, 11, torch.Generator().manual_seed(6))
        sources = 11
    # A lattice's tables get their transpose by a scatter; the random one's breaks the bound: a sort.
    present = (neighbors >= 0).double()
    bounded = operators._bounded_transpose(neighbors, sources, present)
    assert (bounded is not None) == (kind != "random")
    by_ops = operators._bounded_transpose_by_ops(neighbors, sources, present)  # the other devices' path
    assert (by_ops is None) == (bounded is None)
    if bounded is not None:
        for part in ("crow_indices", "col_indices", "values"):
            assert torch.equal(getattr(bounded, part)(), getattr(by_ops, part)()), part
    op = operators.tap_operator(neighbors, sources, torch.float64)
    expected = dense_taps(neighbors, sources)
    torch.testing.assert_close(op.matrix.to_dense(), expected, rtol=0, atol=0)
    torch.testing.assert_close(op.transpose.to_dense(), expected.T, rtol=0, atol=0)
    for matrix in (op.matrix, op.transpose):  # int32 indices where they fit: the faster CSR product
        assert matrix.crow_indices().dtype == matrix.col_indices().dtype == torch.int32


def test_sparse_times_dense_ignores_what_its_fresh_output_held(device):
    """On the CPU the product is written in place into an uninitialised table with beta=0: whatever the table
    held, NaNs included, must not reach the result, also in rows without entries (other devices start from
    zeros)."""
    gen = torch.Generator().manual_seed(4)
    neighbors = random_table(30, TAPS, 30, gen).to(device)
    op = operators.tap_operator(neighbors, 30, torch.float32)
    dense = torch.randn(30 * TAPS, 5, generator=gen).to(device)
    expected = op.matrix.to_dense() @ dense
    if device == "cpu":
        poisoned = torch.full(expected.shape, float("nan"))
        torch.testing.assert_close(poisoned.addmm_(op.matrix, dense, beta=0), expected)
        sources = op.transpose  # rows of sources no vertex reaches hold no entries
        assert bool((sources.crow_indices().diff() == 0).any())
        grad = torch.randn(30, 5, generator=gen)
        poisoned = torch.full((sources.shape[0], 5), float("nan"))
        torch.testing.assert_close(poisoned.addmm_(sources, grad, beta=0), sources.to_dense() @ grad)
    torch.testing.assert_close(operators.sparse_times_dense(op.matrix, dense), expected)


def test_csr_indices_widen_to_int64_beyond_int32():
    assert operators._index_dtype(2**31 - 1) == torch.int32 and operators._index_dtype(2**31) == torch.int64


def test_a_table_changed_in_place_gets_new_matrices():
    gen = torch.Generator().manual_seed(7)
    neighbors = random_table(10, TAPS, 10, gen)
    table = torch.randn(10, 2, generator=gen, dtype=torch.float64)
    weight = torch.randn(TAPS, 2, 2, generator=gen, dtype=torch.float64)
    blur(table, neighbors, weight, method="multiply_first")
    first = operators.tap_operator(neighbors, 10, torch.float64)
    assert operators.tap_operator(neighbors, 10, torch.float64) is first  # built once, reused
    neighbors[:, 1:] = -1  # only the vertex itself is left
    torch.testing.assert_close(blur(table, neighbors, weight, method="multiply_first"), table @ weight[0])
    assert operators.tap_operator(neighbors, 10, torch.float64) is not first


def test_the_switch_selects_the_plain_kernels(monkeypatch):
    gen = torch.Generator().manual_seed(8)
    cloud = random_cloud(10, 5, gen, "cpu")
    features = torch.randn(10, 2, generator=gen, dtype=torch.float64)
    with use_naive_ops():
        assert naive_ops_selected()
        splat(features, cloud.barycentric, cloud.offsets, 5)
        assert not hasattr(cloud.offsets, operators._CACHE_ATTRIBUTE)  # no sparse matrix was built
        with use_naive_ops(False):
            splat(features, cloud.barycentric, cloud.offsets, 5)
            assert hasattr(cloud.offsets, operators._CACHE_ATTRIBUTE)
    assert not naive_ops_selected()


def test_each_fast_kernel_matches_its_naive_twin(device):
    """The kernels themselves, called directly: fast against the oracle module, values and gradients."""
    gen = torch.Generator().manual_seed(11)
    cloud = random_cloud(40, 16, gen, device)
    neighbors = random_table(16, TAPS, 16, gen).to(device)
    features = torch.randn(40, 3, generator=gen, dtype=torch.float64).to(device)
    table = torch.randn(16, 3, generator=gen, dtype=torch.float64).to(device)
    weight = torch.randn(TAPS, 3, 4, generator=gen, dtype=torch.float64).to(device)
    bias = torch.randn(4, generator=gen, dtype=torch.float64).to(device)
    twins = [
        (lambda f: kernels.splat(f, cloud.barycentric, cloud.offsets, 16, True, lattice_ops_naive.DENSITY_EPS),
         lambda f: lattice_ops_naive.splat(f, cloud.barycentric, cloud.offsets, 16), (features,)),
        (lambda t: kernels.slice_features(t, cloud.barycentric, cloud.offsets),
         lambda t: lattice_ops_naive.slice_features(t, cloud.barycentric, cloud.offsets), (table,)),
        (lambda t, w, b: kernels.blur_multiply_first(t, neighbors, w, b),
         lambda t, w, b: lattice_ops_naive.blur_dense(t, neighbors, w, b), (table, weight, bias)),
        (lambda t, w, b: kernels.blur_by_tap(t, neighbors, w, b),
         lambda t, w, b: lattice_ops_naive.blur_by_tap(t, neighbors, w, b), (table, weight, bias)),
    ]
    for fast_fn, naive_fn, inputs in twins:
        results = []
        for fn in (fast_fn, naive_fn):
            leaves = [x.detach().clone().requires_grad_() for x in inputs]
            out = fn(*leaves)
            probe = torch.randn(out.shape, generator=torch.Generator().manual_seed(1), dtype=out.dtype).to(out.device)
            results.append((out.detach(), torch.autograd.grad((out * probe).sum(), leaves)))
        assert_same(results)


def test_the_implementation_argument_picks_the_kernels_whatever_the_switch_says():
    gen = torch.Generator().manual_seed(12)
    features = torch.randn(10, 2, generator=gen, dtype=torch.float64)
    neighbors = random_table(6, TAPS, 6, gen)
    weight = torch.randn(TAPS, 2, 3, generator=gen, dtype=torch.float64)
    for switch in (False, True):
        with use_naive_ops(switch):
            cloud = random_cloud(10, 6, gen, "cpu")
            splat(features, cloud.barycentric, cloud.offsets, 6, implementation="naive")
            assert not hasattr(cloud.offsets, operators._CACHE_ATTRIBUTE)
            splat(features, cloud.barycentric, cloud.offsets, 6, implementation="fast")
            assert hasattr(cloud.offsets, operators._CACHE_ATTRIBUTE)
            table = torch.randn(6, 2, generator=gen, dtype=torch.float64)
            fresh = neighbors.clone()
            blur(table, fresh, weight, method="multiply_first", implementation="naive")
            assert not hasattr(fresh, operators._CACHE_ATTRIBUTE)
            blur(table, fresh, weight, method="multiply_first", implementation="fast")
            assert hasattr(fresh, operators._CACHE_ATTRIBUTE)


def test_calls_the_fast_kernels_cannot_take_go_naive_under_auto_and_are_refused_under_fast():
    gen = torch.Generator().manual_seed(13)
    cloud = random_cloud(12, 6, gen, "cpu")
    features = torch.randn(12, 2, generator=gen, dtype=torch.float64)
    table = torch.randn(6, 2, generator=gen, dtype=torch.float64)
    barycentric = cloud.barycentric.detach().clone().requires_grad_()
    assert choose("auto", "splat", barycentric=barycentric) == "naive"
    assert choose("auto", "blur", chunked=True) == "naive"
    assert choose("auto", "splat", barycentric=cloud.barycentric) == "fast"
    for op in (lambda b: splat(features, b, cloud.offsets, 6), lambda b: slice_features(table, b, cloud.offsets)):
        grad_auto, = torch.autograd.grad(op(barycentric).sum(), barycentric)
        assert not hasattr(cloud.offsets, operators._CACHE_ATTRIBUTE)  # the naive kernels ran
        expected = barycentric.detach().clone().requires_grad_()
        with use_naive_ops():
            grad_naive, = torch.autograd.grad(op(expected).sum(), expected)
        torch.testing.assert_close(grad_auto, grad_naive)
    with pytest.raises(ValueError, match="barycentric"):
        splat(features, barycentric, cloud.offsets, 6, implementation="fast")
    with pytest.raises(ValueError, match="barycentric"):
        slice_features(table, barycentric, cloud.offsets, implementation="fast")
    neighbors = random_table(6, TAPS, 6, gen)
    weight = torch.randn(TAPS, 2, 3, generator=gen, dtype=torch.float64)
    with pytest.raises(ValueError, match="chunked"):
        blur(table, neighbors, weight, chunk_size=2, implementation="fast")
    torch.testing.assert_close(blur(table, neighbors, weight, chunk_size=2),
                               blur(table, neighbors, weight, implementation="naive"))
    with pytest.raises(ValueError, match="implementation"):
        blur(table, neighbors, weight, implementation="sparse")


def test_a_model_under_inference_mode_gives_the_reference_flow():
    from egoflow.models.egoflow_net import build_model

    torch.manual_seed(9)
    model = build_model("tiny").eval()
    pc1 = torch.rand(2, 64, 3) * 4
    pc2 = pc1 + 0.05
    flows = []
    for reference in (False, True):
        with torch.inference_mode(), use_naive_ops(reference):  # inference tensors: no version counter
            flows.append(model(pc1, pc2).flow)
    torch.testing.assert_close(flows[0], flows[1], rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------- training: the same losses with both paths

def test_five_training_steps_give_the_same_losses_with_both_paths(write_pairs, tmp_path):
    from egoflow.data.dataset import PairDataset, collate_pairs
    from sampling import sampling
    from egoflow.training.config import resolve_run_config
    from egoflow.training.module import EgoFlowModule

    path = write_pairs(tmp_path / "pairs.h5", pairs=2, points=300)
    dataset = PairDataset([path], sampling(num_points=96), train=False)
    batch = collate_pairs([dataset[0], dataset[1]])
    config = resolve_run_config(model="tiny", train={"mode": "hybrid", "batch_size": 2, "seed": 0},
                                model_overrides={"iters_train": 2, "iters_eval": 2})
    histories = []
    for reference in (False, True):
        torch.manual_seed(0)
        module = EgoFlowModule(config)
        module.train()
        optimizer = torch.optim.Adam(module.parameters(), lr=1e-3)
        losses = []
        with use_naive_ops(reference):
            for step in range(5):
                torch.manual_seed(100 + step)  # the same dropout masks on both paths
                optimizer.zero_grad()
                total = module.loss_terms(batch)["total"]
                total.backward()
                optimizer.step()
                losses.append(total.item())
        histories.append(losses)
    fast, plain = (np.array(h) for h in histories)
    assert np.all(np.isfinite(fast)) and fast[0] != fast[-1]  # it trained
    np.testing.assert_allclose(fast, plain, rtol=1e-3)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_compiled_column_sort_gives_the_sorted_transpose(dtype):
    gen = torch.Generator().manual_seed(9)
    rows = torch.arange(300).repeat_interleave(2)
    cols = torch.randint(0, 50, (600,), generator=gen) * 3  # two of every three columns empty
    values = torch.rand(600, generator=gen, dtype=dtype)
    compiled = operators.SparseOperator.from_rows(rows, cols, values, (300, 150)).transpose
    by_sort = operators.SparseOperator.from_rows(rows, cols, values, (300, 150), operators._stable_order(cols, 150)).transpose
    for part in ("crow_indices", "col_indices", "values"):
        assert torch.equal(getattr(compiled, part)(), getattr(by_sort, part)()), part


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_compiled_operator_builds_match_the_tensor_ops(dtype):
    """The CPU's compiled loops build the same point and tap matrices (and transposes) as the tensor ops of
    the other devices, bit for bit."""
    scale = lattice_cloud("cpu", points=40)[0]
    cloud = scale.pc1
    weights = cloud.barycentric.detach().to(dtype).reshape(-1)
    compiled = operators._point_operators_compiled(cloud.offsets, weights, cloud.num_vertices, 1e-5)
    by_ops = operators._point_operators_by_ops(cloud.offsets, weights, cloud.num_vertices, 1e-5)
    for a, b in zip(compiled, by_ops):
        for x, y in ((a.matrix, b.matrix), (a.transpose, b.transpose)):
            for part in ("crow_indices", "col_indices", "values"):
                assert torch.equal(getattr(x, part)(), getattr(y, part)()), part
    for neighbors in (cloud.blur_neighbors, scale.correlation_patches()[1]):
        index = operators._index_dtype(neighbors.numel() * 100)
        cols, values = operators.tap_columns(neighbors.numpy(), operators._NUMPY_INDEX[index], operators._NUMPY_FLOAT[dtype])
        expected = operators._tap_columns_by_ops(neighbors, index, dtype)
        assert torch.equal(torch.from_numpy(cols), expected[0]) and torch.equal(torch.from_numpy(values), expected[1])
