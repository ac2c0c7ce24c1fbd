"""The refinement options (train.refine, train.pose_init) and the refinement diagnostics of `egoflow test`."""

from __future__ import annotations

import json
import math

import pytest
import torch

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow import geometry, losses
from egoflow.data.dataset import PairDataset
from egoflow.training.config import resolve_run_config
from egoflow.training.module import EgoFlowModule, draw_iterations, init_pose_net
from egoflow.evaluation.step_diagnostics import refinement_check, step_rows
from egoflow.evaluation import suite as testing

from sampling import sampling

POINTS = 96


def _config(refine: dict | None = None, pose_init: str = "zero", iters: int = 2) -> dict:
    train = {"mode": "full", "batch_size": 2, "seed": 0, "pose_init": pose_init}
    if refine:
        train["refine"] = refine
    return resolve_run_config(model="tiny", train=train,
                              data={"num_points": POINTS, "eval_num_points": POINTS, "num_workers": 0},
                              model_overrides={"iters_train": iters, "iters_eval": iters})


def _pose(yaw_deg: float, t) -> torch.Tensor:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    pose = torch.eye(4, dtype=torch.float64)
    pose[:3, :3] = torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=torch.float64)
    pose[:3, 3] = torch.tensor(t, dtype=torch.float64)
    return pose


def test_step_weights_are_normalised_uniform_or_geometric():
    assert losses.refinement_step_weights(4, "uniform", 0.8) == pytest.approx([0.25] * 4)
    assert losses.refinement_step_weights(3, "increasing", 0.5) == pytest.approx([0.25 / 1.75, 0.5 / 1.75, 1 / 1.75])
    with pytest.raises(ValueError, match="uniform or increasing"):
        losses.refinement_step_weights(3, "decreasing", 0.5)


def test_every_step_loss_is_the_weighted_sum_of_the_partial_products_losses():
    step1, step2 = _pose(3.0, [0.1, 0.0, 0.2]), _pose(-1.0, [0.0, 0.05, -0.1])
    gt = _pose(2.5, [0.12, 0.03, 0.15])
    steps = [step1[None], step2[None]]
    euler_gt, t_gt = geometry.matrix_to_euler(gt[None, :3, :3]), gt[None, :3, 3]
    got = losses.every_step_rigid_loss(steps, euler_gt, t_gt, 10.0, [0.3, 0.7])

    def one(p):  # the rigid loss of one pose, written out for this case
        e = geometry.matrix_to_euler(p[None, :3, :3])
        return 10.0 * torch.linalg.vector_norm(e - euler_gt) + torch.linalg.vector_norm(p[None, :3, 3] - t_gt)
    expected = 0.3 * one(step1) + 0.7 * one(step2 @ step1)
    torch.testing.assert_close(got, expected)


def test_detach_between_steps_cuts_the_path_through_the_moved_cloud_but_keeps_the_pose():
    torch.manual_seed(0)
    model = EgoFlowModule(_config(pose_init="xavier")).model  # a non-zero last layer: the steps move the cloud
    pc1, pc2 = torch.rand(1, POINTS, 3) * 4, torch.rand(1, POINTS, 3) * 4

    def pose_grads(detach: bool, of: str):
        model.zero_grad()
        out = model(pc1, pc2, iters=2, detach_between_steps=detach)
        getattr(out, of).abs().sum().backward()
        return [p.grad for p in model.pose_net.parameters()]

    through_cloud = pose_grads(False, "flow_nonrigid")
    assert any(g is not None and g.abs().sum() > 0 for g in through_cloud)
    cut = pose_grads(True, "flow_nonrigid")
    assert all(g is None or g.abs().sum() == 0 for g in cut)
    kept = pose_grads(True, "pose")  # the composed pose still trains every step
    assert any(g is not None and g.abs().sum() > 0 for g in kept)


def test_random_iterations_draw_in_range_and_repeat_for_a_step():
    draws = [draw_iterations((2, 4), seed=0, step=s) for s in range(200)]
    assert set(draws) == {2, 3, 4}
    assert draws == [draw_iterations((2, 4), seed=0, step=s) for s in range(200)]  # every DDP rank agrees


def test_training_uses_the_drawn_iterations(monkeypatch, tmp_path, write_pairs):
    module = EgoFlowModule(_config(refine={"random_iters": [1, 3]}))
    seen = []
    forward = module.model.forward
    monkeypatch.setattr(module.model, "forward", lambda *a, **k: seen.append(k["iters"]) or forward(*a, **k))
    path = write_pairs(tmp_path / "a.h5", pairs=2, points=600)
    ds = PairDataset([path], sampling(num_points=POINTS), train=False)
    batch = {k: torch.stack([ds[0][k], ds[1][k]]) for k in ds[0] if k != "pair_id"} | {"pair_id": ["a", "b"]}
    module.train()
    module.loss_terms(batch)
    assert seen and 1 <= seen[0] <= 3
    module.eval()
    module.loss_terms(batch)
    assert seen[-1] is None  # evaluation uses iters_eval


def test_pose_initialisations():
    torch.manual_seed(0)
    zero = EgoFlowModule(_config(pose_init="zero")).model.pose_net
    assert zero.fc_out.weight.abs().sum() == 0 and zero.fc_out.bias.abs().sum() == 0
    xavier = EgoFlowModule(_config(pose_init="xavier")).model.pose_net
    assert all(p.abs().sum() == 0 for n, p in xavier.named_parameters() if p.dim() == 1)
    fc = xavier.fc[0].weight  # (out, in)
    assert fc.std().item() == pytest.approx(math.sqrt(2 / sum(fc.shape)), rel=0.15)
    taps = xavier.down[0].blur.tap_weight  # (T, in, out): fans in·T and out·T
    t, cin, cout = taps.shape
    assert taps.std().item() == pytest.approx(math.sqrt(2 / (t * cin + t * cout)), rel=0.15)
    with pytest.raises(ValueError, match="zero or xavier"):
        init_pose_net(xavier, "orthogonal")


def test_step_rows_start_at_the_ground_truth_and_end_at_zero_for_steps_that_compose_to_it():
    step1, step2 = _pose(4.0, [0.2, 0.0, 0.1]), _pose(1.0, [-0.05, 0.02, 0.3])
    gt = step2 @ step1
    rows = step_rows([step1, step2], gt)
    assert [r["step"] for r in rows] == [0, 1, 2]
    assert rows[0]["residual_RLE"] == pytest.approx(float(gt[:3, 3].norm()))
    assert rows[0]["residual_ROE"] == pytest.approx(5.0, abs=1e-6)
    assert rows[1]["step_rotation_deg"] == pytest.approx(4.0, abs=1e-6)
    assert rows[2]["step_translation_m"] == pytest.approx(float(step2[:3, 3].norm()))
    assert rows[2]["residual_RLE"] == pytest.approx(0.0, abs=1e-9)
    assert rows[2]["residual_ROE"] == pytest.approx(0.0, abs=1e-4)


def _aligned_samples(n=3):
    g = torch.Generator().manual_seed(0)
    out = []
    for i in range(n):
        pose = _pose(2.0 * i, [0.1, 0.0, 0.3]).float()
        pc1 = torch.rand(200, 3, generator=g) * 5
        out.append({"pc1": pc1, "pc2": geometry.apply_pose(pose, pc1), "pose": pose, "has_pose": torch.tensor(True)})
    return out


def test_refinement_check_scores_an_oracle_and_a_still_step():
    def oracle(pc1, pc2):  # same points in both clouds: the centroid shift is the exact correction
        step = torch.eye(4).expand(pc1.shape[0], 4, 4).clone()
        step[:, :3, 3] = pc2.mean(dim=1) - pc1.mean(dim=1)
        return step

    good = refinement_check(oracle, _aligned_samples())
    assert good["pairs"] == 3
    assert good["aligned_step_translation_m"] == pytest.approx(0.0, abs=1e-5)
    assert good["offset_fraction_undone"] == pytest.approx(1.0, abs=1e-4)
    assert good["offset_residual_m"] == pytest.approx(0.0, abs=1e-4)
    still = refinement_check(lambda pc1, pc2: torch.eye(4)[None], _aligned_samples())
    assert still["offset_fraction_undone"] == pytest.approx(0.0, abs=1e-6)
    assert still["offset_residual_m"] == pytest.approx(0.3, abs=1e-5)


@pytest.mark.parametrize("max_depth", [12.0, 20.0])
def test_egoflow_test_cuts_at_the_checkpoints_depth_and_a_baseline_at_the_published_one(tmp_path, write_pairs,
                                                                                       max_depth):
    torch.manual_seed(0)
    module = EgoFlowModule(resolve_run_config(model="tiny", data={"max_depth": max_depth, "num_workers": 0}))
    ckpt = tmp_path / "model.ckpt"
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": {"config": module.config}}, ckpt)
    data = write_pairs(tmp_path / "test.h5", pairs=1, points=600)  # depths 1 to 40 m
    for name, checkpoint, baseline, depth in (("model", ckpt, None, max_depth), ("zero", None, "zero", MAX_DEPTH_M)):
        opts = testing.TestOptions(data=[data], out=tmp_path / name, points=None, seed=0, renders=1)
        result = testing.run_tests(opts, checkpoint, baseline=baseline)[0]
        assert json.loads((tmp_path / name / "metrics.json").read_text())["max_depth"] == depth
        z = next(iter(result.predictions.values())).pc1[:, 2]
        assert depth - 3 < z.max() < depth  # the points it scored: every one nearer than the cut


def test_egoflow_test_writes_the_protocol_the_step_table_and_the_check(tmp_path, write_pairs):
    torch.manual_seed(0)
    module = EgoFlowModule(_config())
    ckpt = tmp_path / "model.ckpt"
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": {"config": module.config}}, ckpt)
    data = write_pairs(tmp_path / "test.h5", pairs=2, points=600)
    opts = testing.TestOptions(data=[data], out=tmp_path / "out", points=64, seed=5, renders=0, refinement_check=True)
    testing.run_tests(opts, ckpt, iters=[1, 3])
    for k in (1, 3):
        payload = json.loads((tmp_path / "out" / f"K{k}" / "metrics.json").read_text())
        assert payload["points"] == 64 and payload["seed"] == 5 and payload["iters"] == k
        assert payload["checkpoint"] == str(ckpt) and payload["data"] == [str(data)]
        assert [r["step"] for r in payload["refinement_steps"]] == list(range(k + 1))
    assert (tmp_path / "out" / "residual_vs_step.png").stat().st_size > 0
    check = json.loads((tmp_path / "out" / "refinement_check.json").read_text())
    assert check["pairs"] == 2 and check["aligned_step_translation_m"] >= 0
    again = testing.run_tests(testing.TestOptions(data=[data], out=tmp_path / "again", points=64, seed=5, renders=0), ckpt,
                      iters=[1])
    first = json.loads((tmp_path / "out" / "K1" / "metrics.json").read_text())["metrics"]
    assert again[0].means == pytest.approx(first)  # same seed: identical numbers
