"""Networks at tiny widths: configuration, architecture table, batching, pose refinement, gradients."""

from __future__ import annotations

import shutil
from types import SimpleNamespace

import pytest
import torch

from egoflow.base.errors import ConfigError
from egoflow.base.presets import configs_root, load_preset, preset_names
from egoflow import geometry
from egoflow.models.egoflow_net import EgoFlowNet, build_model
from egoflow.models.posenet import vertex_mean, vertex_moments
from egoflow.models.config import load_model_config
from egoflow.models.published_layout import (flow_reference_modules, flow_reference_shapes, pose_reference_shapes,
                                             reference_state_dict_shapes)

pytestmark = pytest.mark.usefixtures("one_thread")


def count_reference_parameters(shapes: dict[str, tuple[int, ...]]) -> int:
    """Learnable parameters of a reference layout (the int64 ``*_indices`` buffers excluded)."""
    total = 0
    for name, shape in shapes.items():
        if not name.endswith("_indices"):
            n = 1
            for d in shape:
                n *= d
            total += n
    return total


def _clouds(batch: int, n: int, seed: int = 0, m: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    lo, hi = torch.tensor([-6.0, -2.0, 2.0]), torch.tensor([6.0, 1.5, 14.0])
    pc1 = lo + (hi - lo) * torch.rand(batch, n, 3, generator=gen)
    pose = geometry.pose_from_euler(torch.tensor([[0.0, 0.05, 0.0]]).expand(batch, 3),
                                    torch.tensor([[0.2, 0.0, -0.5]]).expand(batch, 3))
    pc2 = geometry.apply_pose(pose, lo + (hi - lo) * torch.rand(batch, m or n, 3, generator=gen))
    return pc1, pc2


def _tiny(**overrides) -> EgoFlowNet:
    torch.manual_seed(0)
    return build_model("tiny", **overrides).eval()


# --- configuration ----------------------------------------------------------------------------

def test_presets_are_package_resources_and_paths_work(tmp_path):
    assert {"paper", "w8", "small", "tiny"} <= set(preset_names("model"))
    src = configs_root().joinpath("model", "tiny.yaml")
    copy = tmp_path / "mine.yaml"
    shutil.copyfile(str(src), copy)
    assert load_model_config(str(copy)).flow == load_model_config("tiny").flow
    assert load_preset("model", "paper")["name"] == "paper"


def test_small_preset_sits_between_tiny_and_w8():
    sizes = {name: sum(p.numel() for p in build_model(name).parameters()) for name in ("tiny", "small", "w8")}
    assert sizes["tiny"] < sizes["small"] < sizes["w8"]
    torch.manual_seed(0)
    model = build_model("small", iters_eval=2).eval()
    pc1 = torch.randn(1, 64, 3) * 4.0
    with torch.no_grad():
        out = model(pc1, pc1 + 0.1)
    assert out.flow.shape == (1, 64, 3) and torch.isfinite(out.flow).all()


def test_config_errors_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match="unknown model preset 'nope'.*paper"):
        load_model_config("nope")
    raw = load_preset("model", "tiny")
    raw["flow"]["scales"][3]["down"] = [8, -1]
    with pytest.raises(ConfigError, match=r"flow\.scales\[3\]\.down"):
        load_model_config(raw)
    with pytest.raises(ConfigError, match="variant"):
        load_model_config("tiny", variant="rigid")
    with pytest.raises(ConfigError, match="iters_eval"):
        load_model_config("tiny", iters_eval=0)
    with pytest.raises(ConfigError, match="lattice_tables"):
        load_model_config("tiny", lattice_tables="binary")
    bad = tmp_path / "bad.yaml"
    bad.write_text("flow: [unclosed")
    with pytest.raises(ConfigError, match="bad.yaml: not valid YAML"):
        load_model_config(str(bad))


def test_config_round_trips_through_plain_data():
    for cfg in (load_model_config("paper"), load_model_config("tiny", lattice_tables="sorted")):
        assert load_model_config(cfg.to_dict()) == cfg


def test_the_model_config_picks_the_lattice_tables_and_the_ops_switch_does_not():
    from egoflow.lattice import hashing
    from egoflow.layers.lattice_ops import use_naive_ops

    pc1 = torch.rand(2, 64, 3, generator=torch.Generator().manual_seed(3)) * 4
    flows = {}
    for tables in ("auto", "hashed", "sorted"):
        torch.manual_seed(0)
        model = build_model("tiny", lattice_tables=tables).eval()
        assert model.config.lattice_tables == tables
        for naive in (False, True):
            with use_naive_ops(naive):
                pyramid = model.build_cloud(pc1)
            assert isinstance(pyramid.tables[0], hashing.KeyTable) == (tables != "sorted")  # CPU: auto = hashed
        with torch.no_grad():
            flows[tables] = model(pc1, pc1 + 0.05).flow
    assert build_model("tiny").config.lattice_tables == "auto"  # the default
    torch.testing.assert_close(flows["hashed"], flows["sorted"], rtol=0, atol=0)
    torch.testing.assert_close(flows["auto"], flows["sorted"], rtol=0, atol=0)


# --- architecture table -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def published_keys(golden_file) -> dict[str, tuple[int, ...]]:
    out = {}
    for line in golden_file("hplflownet_state_dict_keys.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            key, shape, _ = line.split("\t")
            out[key] = tuple(int(x) for x in shape.strip("()").split(",") if x.strip())
    return out


def test_paper_table_reproduces_the_published_state_dict_layout(published_keys):
    ours = flow_reference_shapes(load_model_config("paper").flow)
    assert list(ours.items()) == list(published_keys.items())


def test_w8_table_reproduces_the_golden_reduced_models(load_golden):
    cfg = load_model_config("w8")
    for name, layout in (("hplflownet_w8.npz", flow_reference_shapes(cfg.flow)),
                         ("posenet_w8.npz", pose_reference_shapes(cfg.pose)),
                         ("egoflow_w8_k2.npz", reference_state_dict_shapes(cfg))):
        g = load_golden(name)
        assert layout == {k[3:]: tuple(v.shape) for k, v in g.items() if k.startswith("sd/")}, name


def test_parameter_counts_match_the_reference_layout_per_part(published_keys):
    model = build_model("paper", variant="total")
    net = model.flow_net
    assert sum(p.numel() for p in net.parameters()) == count_reference_parameters(published_keys)
    counts = model.parameter_counts()
    assert counts["flow_net"] == counts["total"] == count_reference_parameters(published_keys)
    assert sum(v for k, v in counts.items() if k.startswith("flow_net.")) == counts["flow_net"]
    for ref, ours in flow_reference_modules(net.widths).items():
        ref_part = {k: v for k, v in published_keys.items() if k.startswith(ref + ".")}
        assert sum(p.numel() for p in net.get_submodule(ours).parameters()) == count_reference_parameters(ref_part), ref


# --- the model ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_run():
    """One tiny model, one batch of two clouds of different sizes per side, K = 3, no gradients."""
    model = _tiny(iters_eval=2)
    pc1, pc2 = _clouds(2, 160, seed=1, m=150)
    with torch.no_grad():
        out = model(pc1, pc2, iters=3)
    return model, pc1, pc2, out


def test_outputs_have_the_contract_shapes(tiny_run):
    _, _, _, out = tiny_run
    assert out.flow.shape == out.flow_nonrigid.shape == (2, 160, 3)
    assert out.pose.shape == (2, 4, 4) and out.euler.shape == out.translation.shape == (2, 3)
    assert len(out.iteration_poses) == len(out.iteration_euler) == len(out.iteration_translation) == 3
    # Only the pose network's scales are rebuilt between iterations; all of them after the last.
    assert [len(s) for s in out.lattice_sizes] == [3, 3, 7]
    assert torch.isfinite(out.flow).all()


def test_pose_composes_and_total_flow_is_nonrigid_plus_ego_motion(tiny_run):
    _, pc1, _, out = tiny_run
    composed = geometry.identity_pose(2)
    for step in out.iteration_poses:
        composed = step @ composed
    torch.testing.assert_close(out.pose, composed)
    torch.testing.assert_close(out.flow - out.flow_nonrigid, geometry.apply_pose(out.pose, pc1) - pc1,
                               atol=1e-5, rtol=0)
    torch.testing.assert_close(geometry.euler_to_matrix(out.euler), out.pose[:, :3, :3], atol=1e-6, rtol=0)


def test_refinement_matches_a_plain_loop(tiny_run):
    """The K-step recurrence written out directly: the pose network on (pc1_i, pc2), pc1_(i+1) = dT_i pc1_i.

    (Moving the cloud step by step, as the reference does: re-applying the composed pose instead
    changes coordinates by an ulp, which can move a point to another simplex.)
    """
    model, pc1, pc2, out = tiny_run
    moved = pc1
    with torch.no_grad():
        for i in range(3):
            pyramid = model.build_lattice(moved, pc2, 3)
            t, e, _ = model.pose_net(moved.reshape(-1, 3), pc2.reshape(-1, 3), pyramid)
            step = geometry.pose_from_euler(e, t)
            torch.testing.assert_close(out.iteration_poses[i], step, atol=1e-6, rtol=1e-5)
            moved = geometry.apply_pose(step, moved)
        nonrigid = model.flow_net(moved.reshape(-1, 3), pc2.reshape(-1, 3), model.build_lattice(moved, pc2))
    torch.testing.assert_close(out.flow_nonrigid, nonrigid.reshape(2, -1, 3), atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(out.flow, nonrigid.reshape(2, -1, 3) + moved - pc1, atol=1e-6, rtol=1e-5)


def test_batch_equals_each_sample_alone(tiny_run):
    model, pc1, pc2, batched = tiny_run
    with torch.no_grad():
        alone = model(pc1[1:], pc2[1:], iters=3)
    torch.testing.assert_close(batched.flow[1], alone.flow[0], atol=2e-5, rtol=1e-4)
    torch.testing.assert_close(batched.pose[1], alone.pose[0], atol=1e-6, rtol=1e-5)


def test_constant_pose_head_gives_the_matrix_power():
    model = _tiny()
    head = model.pose_net.fc_out
    step_t, step_e = torch.tensor([0.3, -0.1, 0.5]), torch.tensor([0.02, -0.04, 0.03])
    with torch.no_grad():
        head.weight.zero_()
        head.bias.copy_(torch.cat([step_t, step_e]))
        out = model(*_clouds(1, 128, seed=2), iters=3)
    step = geometry.pose_from_euler(step_e.double(), step_t.double())
    torch.testing.assert_close(out.pose[0].double(), torch.linalg.matrix_power(step, 3), atol=1e-6, rtol=0)


def test_identity_pose_head_reduces_to_the_total_flow_variant():
    model = _tiny(iters_eval=1)
    with torch.no_grad():
        model.pose_net.fc_out.weight.zero_()
        model.pose_net.fc_out.bias.zero_()
    total = EgoFlowNet(load_model_config("tiny", variant="total")).eval()
    total.flow_net.load_state_dict(model.flow_net.state_dict())
    pc1, pc2 = _clouds(2, 128, seed=3)
    with torch.no_grad():
        dec, tot = model(pc1, pc2), total(pc1, pc2)
    assert torch.equal(dec.pose, geometry.identity_pose(2))
    torch.testing.assert_close(dec.flow, tot.flow)
    torch.testing.assert_close(dec.flow, dec.flow_nonrigid)
    assert tot.iteration_poses == [] and torch.equal(tot.pose, geometry.identity_pose(2))


def test_list_of_clouds_of_different_sizes():
    model = _tiny(iters_eval=1)
    a1, a2 = _clouds(1, 150, seed=5, m=120)
    b1, b2 = _clouds(1, 90, seed=6, m=170)
    with torch.no_grad():
        out = model([a1[0], b1[0]], [a2[0], b2[0]])
        alone = model(b1, b2)
    assert [f.shape for f in out.flow] == [(150, 3), (90, 3)]
    torch.testing.assert_close(out.flow[1], alone.flow[0], atol=2e-5, rtol=1e-4)
    torch.testing.assert_close(out.euler[1], alone.euler[0], atol=1e-6, rtol=1e-5)


def test_iterations_differ_between_training_and_inference():
    model = _tiny(iters_train=1, iters_eval=2)
    pc1, pc2 = _clouds(1, 96, seed=7)
    with torch.no_grad():
        assert len(model.train()(pc1, pc2).iteration_poses) == 1
        assert len(model.eval()(pc1, pc2).iteration_poses) == 2


def test_gradients_reach_the_pose_network_through_the_moved_cloud():
    model = _tiny(iters_eval=2)
    out = model(*_clouds(1, 128, seed=8))
    head = model.pose_net.fc_out
    # The non-rigid flow depends on the pose only through the moved coordinates the point MLPs read.
    (grad_nr,) = torch.autograd.grad((out.flow_nonrigid ** 2).sum(), head.weight, retain_graph=True)
    assert grad_nr.abs().sum() > 0
    (grad_t,) = torch.autograd.grad(out.translation.sum(), head.bias)
    assert grad_t[:3].abs().sum() > 0


def test_lattice_gradient_adds_the_path_through_el_minus_gr():
    model = _tiny(iters_eval=2)
    clouds = _clouds(1, 128, seed=8)
    grads = []
    for lattice_gradient in (False, True):
        out = model(*clouds, lattice_gradient=lattice_gradient)
        (grad,) = torch.autograd.grad((out.flow_nonrigid ** 2).sum(), model.pose_net.fc_out.weight)
        grads.append(grad)
    # Same forward values either way; only the backward gains the lattice's position term.
    assert grads[0].abs().sum() > 0 and not torch.allclose(grads[0], grads[1])


@pytest.mark.parametrize("variant", ["decomposed", "total"])
def test_the_cycle_pass_reusing_pc1_gives_the_same_flow_and_gradients(variant):
    # The second pass (anchor -> pc1) takes pc1's lattice and pose features from the first pass.
    model = _tiny(iters_eval=2, variant=variant)
    pc1, pc2 = _clouds(2, 96, seed=9)
    results = []
    for reuse in (False, True):
        first = model(pc1, pc2, keep_source=reuse)
        anchor = pc1 + 0.5 * first.flow.detach()
        second = model(anchor, pc1, target=first.source if reuse else None)
        loss = (first.flow ** 2).sum() + (second.flow ** 2).sum()
        results.append((first.flow, second.flow, torch.autograd.grad(loss, list(model.parameters()))))
    (flow1, flow2, grads), (reused1, reused2, reused_grads) = results
    assert torch.equal(flow1, reused1) and torch.equal(flow2, reused2)
    for plain, reused in zip(grads, reused_grads):
        torch.testing.assert_close(plain, reused, rtol=1e-4, atol=1e-5)  # float32: the sums run in another order


def test_dropout_only_in_training():
    model = _tiny().train()
    pc1, pc2 = _clouds(1, 96, seed=9)
    with torch.no_grad():
        t1, t2 = model(pc1, pc2, iters=1).euler, model(pc1, pc2, iters=1).euler
    assert not torch.equal(t1, t2)
    assert model.pose_net.dropout.p == model.config.pose.dropout


def test_bad_inputs_are_refused():
    model = _tiny()
    pc1, pc2 = _clouds(2, 64)
    with pytest.raises(ValueError, match="pc1"):
        model(pc1[..., :2], pc2)
    with pytest.raises(ValueError, match="2 clouds, pc2 1"):
        model(pc1, pc2[:1])


def test_vertex_mean_matches_a_per_sample_loop():
    gen = torch.Generator().manual_seed(0)
    feats = torch.randn(50, 4, generator=gen)
    batch = torch.sort(torch.randint(0, 3, (50,), generator=gen)).values
    expected = torch.stack([feats[batch == b].mean(0) for b in range(3)])
    torch.testing.assert_close(vertex_mean(feats, batch, 3), expected)


def test_vertex_moments_match_a_per_sample_loop_and_ignore_scene_scale():
    gen = torch.Generator().manual_seed(1)
    feats = torch.randn(60, 5, generator=gen)
    batch = torch.sort(torch.randint(0, 3, (60,), generator=gen)).values
    keys = torch.randint(-40, 40, (60, 3), generator=gen)
    cloud = SimpleNamespace(vertex_batch=batch, keys=torch.cat([keys, -keys.sum(1, keepdim=True)], 1))
    expected = []
    for b in range(3):
        f, p = feats[batch == b], keys[batch == b].float()
        p = p - p.mean(0)
        p = p / p.square().sum(1).mean().sqrt()
        expected.append(torch.cat([f.mean(0), (f[:, :, None] * p[:, None, :]).mean(0).flatten()]))
    pooled = vertex_moments(feats, cloud, 3)
    torch.testing.assert_close(pooled, torch.stack(expected))
    # The same scene, shifted and twice as large: the same descriptor.
    moved = SimpleNamespace(vertex_batch=batch, keys=cloud.keys * 2 + torch.tensor([6, -2, 4, -8]))
    torch.testing.assert_close(vertex_moments(feats, moved, 3), pooled)


def test_moment_pooling_tells_apart_what_the_mean_cannot():
    # Features +1 on the left half of the scene and -1 on the right, and the mirror image: equal means.
    keys = torch.tensor([[x, 0, 0, -x] for x in (-2, -1, 1, 2)])
    cloud = SimpleNamespace(vertex_batch=torch.zeros(4, dtype=torch.long), keys=keys)
    left = torch.tensor([[1.0], [1.0], [-1.0], [-1.0]])
    assert torch.equal(vertex_mean(left, cloud.vertex_batch, 1), vertex_mean(-left, cloud.vertex_batch, 1))
    assert vertex_moments(left, cloud, 1)[0, 1] < 0 < vertex_moments(-left, cloud, 1)[0, 1]


def test_moment_pooling_model_runs_and_widens_only_the_first_regressor_layer():
    mean_model = _tiny()
    model = _tiny(pose={"pooling": "moments"})
    first = model.pose_net.fc[0].weight
    assert first.shape[1] == 4 * mean_model.pose_net.fc[0].weight.shape[1]
    assert model.config.to_dict()["pose"]["pooling"] == "moments"
    pc1, pc2 = _clouds(2, 64)
    out = model(pc1, pc2)
    assert out.flow.shape == pc1.shape and torch.isfinite(out.pose).all()
    with pytest.raises(ConfigError, match="pooling"):
        build_model("tiny", pose={"pooling": "max"})


def test_a_pose_network_may_correlate_where_hplflownet_does_not():
    """Two pose scales, the correlation at the second (HPLFlowNet correlates from the third on): the lattice
    gets that scale's correlation tables, and the pose regressor's output depends on pc2 through them."""
    scales = [{"factor": 3.0, "down": [8]}, {"factor": 2.0, "down": [8], "corr": {"patch": [4], "out": [8]}}]
    model = _tiny(pose={"scales": scales})
    assert [s.has_correlation for s in model.scales][:3] == [False, True, True]
    assert not _tiny().scales[1].has_correlation  # the preset alone builds no table there
    pc1, pc2 = _clouds(2, 64)
    with torch.no_grad():
        model.pose_net.fc_out.weight.normal_()
        out = model(pc1, pc2, iters=1)
        moved = model(pc1, pc2 + torch.tensor([0.3, 0.0, 0.0]), iters=1)
    assert out.flow.shape == pc1.shape and torch.isfinite(out.pose).all()
    assert not torch.allclose(out.translation, moved.translation)
