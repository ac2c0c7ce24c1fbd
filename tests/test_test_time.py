"""Inference options: test-time self-supervision (egoflow.test_time) and the ICP-refined pose
(egoflow.pose_refinement), as functions, in the evaluation harness and on the command line."""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from poisoned import poisoned
from egoflow.pose_refinement import PoseRefinementSettings, lands_nearer, refine_pose_icp, refined_predictor, \
    static_points
from egoflow.test_time import AdaptationSettings, adapt, adapted_predictor, self_supervised_loss
from egoflow.evaluation.harness import evaluate
from egoflow.evaluation.loading import eval_dataset, load_network
from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.evaluation.predictors import network_predictor

runner = CliRunner()
pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, tiny_checkpoint):
    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt")


@pytest.fixture(scope="module")
def pairs(tmp_path_factory, write_pairs):
    return write_pairs(tmp_path_factory.mktemp("pairs") / "pairs.h5", pairs=3, points=300)


def _clouds(dataset, i):
    sample = dataset[i]
    return sample["pc1"][None], sample["pc2"][None]


def _state(network):
    return {k: v.detach().clone() for k, v in network.state_dict().items()}


# --- test-time self-supervision ----------------------------------------------------------------

def test_adaptation_lowers_the_self_supervised_loss_and_leaves_the_callers_weights(checkpoint, pairs):
    network = load_network(checkpoint).network
    before = _state(network)
    for i in (0, 1):  # two pairs: not a property of one cloud
        pc1, pc2 = _clouds(eval_dataset([pairs], 200, MAX_DEPTH_M, seed=0), i)
        with torch.no_grad():
            loss_before = float(self_supervised_loss(network, pc1, pc2)[0])
        adapted = adapt(network, pc1, pc2, AdaptationSettings(steps=5, lr=1e-3))
        with torch.no_grad():
            loss_after = float(self_supervised_loss(adapted, pc1, pc2)[0])
        assert loss_after < 0.95 * loss_before
        assert adapted is not network
        assert any(not torch.equal(v, adapted.state_dict()[k]) for k, v in before.items())
    assert all(torch.equal(v, network.state_dict()[k]) for k, v in before.items())


def test_every_pair_starts_from_the_callers_weights(checkpoint, pairs):
    loaded = load_network(checkpoint)
    dataset = eval_dataset([pairs], 200, MAX_DEPTH_M, seed=0)
    settings = AdaptationSettings(steps=3, lr=1e-3)
    predict = adapted_predictor(loaded.network, settings)
    with torch.no_grad():
        first_on_1 = predict(*_clouds(dataset, 1))[0]
        predict(*_clouds(dataset, 0))
        again_on_1 = predict(*_clouds(dataset, 1))[0]
        fresh_on_1 = adapted_predictor(load_network(checkpoint).network, settings)(*_clouds(dataset, 1))[0]
        unadapted = loaded.network(*_clouds(dataset, 1)).flow
    assert torch.equal(first_on_1, again_on_1)
    assert torch.equal(first_on_1, fresh_on_1)
    assert not torch.allclose(first_on_1, unadapted)  # the steps did change the prediction


def test_ground_truth_never_reaches_the_adaptation(checkpoint, pairs):
    """The harness runs the adapting predictor under no_grad on samples whose flow and pose are the truth,
    and again on the same clouds with both poisoned: the predictions are identical."""
    loaded = load_network(checkpoint)
    samples = list(eval_dataset([pairs], 200, MAX_DEPTH_M, seed=0))
    predict = adapted_predictor(loaded.network, AdaptationSettings(steps=2, lr=1e-3))
    true = evaluate("a", predict, samples, progress=False, keep=None)
    bad = evaluate("b", predict, poisoned(samples), progress=False, keep=None)
    plain = evaluate("c", network_predictor(loaded, None), samples, progress=False, keep=None)
    for pair_id, p in true.predictions.items():
        assert np.array_equal(p.flow, bad.predictions[pair_id].flow)
        assert np.array_equal(p.pose, bad.predictions[pair_id].pose)
        assert not np.allclose(p.flow, plain.predictions[pair_id].flow)
    assert true.means["EPE3D"] != bad.means["EPE3D"]  # the poison did reach the metrics


# --- ICP-refined pose --------------------------------------------------------------------------

def _pose(yaw_deg, t):
    a = math.radians(yaw_deg)
    pose = np.eye(4)
    pose[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    pose[:3, 3] = t
    return pose


def _room(n=3000, seed=0):
    """Points on a floor, two walls and a box: a scene that fixes all six degrees of freedom."""
    rng = np.random.default_rng(seed)
    k = n // 4
    floor = np.column_stack([rng.uniform(-4, 4, k), np.full(k, -1.5), rng.uniform(2, 12, k)])
    back = np.column_stack([rng.uniform(-4, 4, k), rng.uniform(-1.5, 2, k), np.full(k, 12.0)])
    side = np.column_stack([np.full(k, -4.0), rng.uniform(-1.5, 2, k), rng.uniform(2, 12, k)])
    box = rng.uniform([0.5, -1.5, 5], [1.5, -0.5, 6], size=(n - 3 * k, 3))
    return rng.permutation(np.concatenate([floor, back, side, box]))  # any share of rows spans the room


def _move(points, pose):
    return points @ pose[:3, :3].T + pose[:3, 3]


def _errors(pose, truth):
    rotation = math.degrees(math.acos(np.clip((np.trace(pose[:3, :3].T @ truth[:3, :3]) - 1) / 2, -1, 1)))
    return rotation, float(np.linalg.norm(pose[:3, 3] - truth[:3, 3]))


@pytest.mark.parametrize("truth", [_pose(2.0, [0.1, 0.0, -0.4]), _pose(-3.0, [-0.2, 0.05, 0.3])])
def test_icp_from_the_true_pose_stays_there(truth):
    pc1 = _room()
    flow = _move(pc1, truth) - pc1
    new_flow, pose, static = refine_pose_icp(pc1, _move(pc1, truth), flow, np.zeros_like(pc1), truth)
    rotation, translation = _errors(pose, truth)
    assert rotation < 0.01 and translation < 1e-3
    assert np.abs(new_flow - flow).max() < 5e-3
    assert static.sum() == math.ceil(PoseRefinementSettings().static_fraction * len(pc1))


@pytest.mark.parametrize("truth, offset", [(_pose(2.0, [0.1, 0.0, -0.4]), _pose(0.5, [0.08, -0.03, 0.05])),
                                           (_pose(-3.0, [-0.2, 0.05, 0.3]), _pose(-0.4, [-0.05, 0.06, -0.08]))])
def test_icp_from_a_perturbed_pose_moves_to_the_truth_on_a_rigid_pair(truth, offset):
    pc1 = _room(seed=1)
    guess = offset @ truth
    guess_flow = _move(pc1, guess) - pc1
    _, pose, _ = refine_pose_icp(pc1, _move(pc1, truth), guess_flow, np.zeros_like(pc1), guess)
    start, end = _errors(guess, truth), _errors(pose, truth)
    assert end[0] < 0.2 * start[0] and end[1] < 0.2 * start[1]


def test_static_rule_picks_the_points_with_the_smallest_residual():
    nonrigid = np.zeros((10, 3))
    nonrigid[:, 1] = [0.9, 0.0, 0.5, 0.01, 0.3, 0.02, 0.8, 0.04, 0.03, 0.2]
    assert np.flatnonzero(static_points(nonrigid, 0.7)).tolist() == [1, 3, 4, 5, 7, 8, 9]
    assert np.flatnonzero(static_points(nonrigid, 0.3)).tolist() == [1, 3, 5]
    assert static_points(nonrigid, 0.01).sum() == 3  # no rigid motion from fewer
    assert static_points(nonrigid, 1.0).all()


@pytest.mark.parametrize("residual", ["keep", "recompute"])
def test_the_points_judged_dynamic_keep_or_recompute_their_residual(residual):
    truth = _pose(2.0, [0.1, 0.0, -0.4])
    pc1 = _room(seed=2)
    moving = np.zeros(len(pc1), dtype=bool)
    moving[::5] = True  # a fifth of the points move by 1 m more
    nonrigid = np.where(moving[:, None], [0.0, 0.0, 1.0], 0.0)
    guess = _pose(0.5, [0.06, 0.0, -0.05]) @ truth
    flow = _move(pc1, guess) - pc1 + nonrigid
    settings = PoseRefinementSettings(static_fraction=0.7, residual=residual)
    new_flow, pose, static = refine_pose_icp(pc1, _move(pc1, truth) + nonrigid, flow, nonrigid, guess, settings)
    assert not (static & moving).any()  # the moving points are never judged static
    refined_rigid = _move(pc1, pose) - pc1
    assert np.allclose(new_flow[static], refined_rigid[static])
    expected = flow if residual == "keep" else refined_rigid + nonrigid
    assert np.allclose(new_flow[~static], expected[~static])
    assert _errors(pose, truth)[1] < 0.2 * _errors(guess, truth)[1]


def test_lands_nearer_compares_each_end_with_the_other_ones_nearest_pc2_point():
    pc2 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    ends = np.array([[0.1, 0.0, 0.0], [0.5, 0.2, 0.0], [3.0, 0.0, 0.0]])
    other_ends = np.array([[0.3, 0.0, 0.0], [0.9, 0.0, 0.0], [3.0, 0.0, 0.0]])
    assert lands_nearer(pc2, ends, other_ends).tolist() == [True, False, True]  # a tie counts as nearer


@pytest.mark.parametrize("residual", ["keep", "recompute"])
def test_the_nearer_rule_judges_the_rest_of_the_scene_static_and_not_a_moving_object(residual):
    truth = _pose(2.0, [0.1, 0.0, -0.4])
    room = _room(seed=4)
    rng = np.random.default_rng(4)
    thing = rng.uniform([-1.0, 0.0, 7.0], [-0.5, 0.5, 7.5], size=(200, 3))  # in the air, away from every surface
    pc1 = np.concatenate([room, thing])
    moving = np.arange(len(pc1)) >= len(room)
    nonrigid = np.where(moving[:, None], [0.0, 0.0, 1.5], 0.0)
    pc2 = _move(pc1, truth) + nonrigid
    guess = _pose(0.5, [0.06, 0.0, -0.05]) @ truth
    flow = np.where(moving[:, None], pc2 - pc1, _move(pc1, guess) - pc1)  # the object's flow right, the pose off
    rules = {}
    for rule in ("residual", "nearer"):
        settings = PoseRefinementSettings(static_fraction=0.1, residual=residual, static_rule=rule)
        rules[rule] = refine_pose_icp(pc1, pc2, flow, nonrigid, guess, settings)
    assert rules["residual"][2].sum() == math.ceil(0.1 * len(pc1))
    new_flow, pose, static = rules["nearer"]
    assert np.array_equal(pose, rules["residual"][1])  # the rule acts after ICP: the same refined pose
    assert static[~moving].mean() > 0.95 and not static[moving].any()
    refined_rigid = _move(pc1, pose) - pc1
    assert np.allclose(new_flow[static], refined_rigid[static])
    expected = flow if residual == "keep" else refined_rigid + nonrigid
    assert np.allclose(new_flow[~static], expected[~static])
    assert _errors(pose, truth)[1] < 0.2 * _errors(guess, truth)[1]


@pytest.mark.parametrize("settings", [PoseRefinementSettings(residual="recompute"),
                                      PoseRefinementSettings(static_fraction=1.0, residual="keep")])
def test_refined_predictor_in_the_harness_lowers_a_perturbed_pose_error(settings):
    """A rigid pair: every point's flow improves where every point takes the refined pose's flow."""
    truth = _pose(2.0, [0.1, 0.0, -0.4])
    guess = _pose(0.5, [0.08, 0.04, 0.0]) @ truth
    pc1 = torch.from_numpy(_room(seed=3).astype(np.float32))
    sample = {"pair_id": "0", "pc1": pc1, "pc2": torch.from_numpy(_move(pc1.numpy(), truth).astype(np.float32)),
              "flow": torch.from_numpy((_move(pc1.numpy(), truth) - pc1.numpy()).astype(np.float32)),
              "pose": torch.from_numpy(truth), "has_pose": True, "has_proj": False, "proj": torch.zeros(3, 4)}

    def perturbed(a, b):
        pose = torch.from_numpy(guess).float()[None]
        return a @ pose[:, :3, :3].transpose(1, 2) + pose[:, None, :3, 3] - a, pose

    before = evaluate("guess", perturbed, [sample], progress=False)
    after = evaluate("icp", refined_predictor(perturbed, settings), [sample], progress=False)
    assert after.means["EPE3D"] < 0.2 * before.means["EPE3D"]
    assert after.means["RLE"] < 0.2 * before.means["RLE"]


# --- the command line --------------------------------------------------------------------------

def test_test_with_both_options_records_them_and_the_cost(checkpoint, pairs, tmp_path):
    out = tmp_path / "t"
    result = runner.invoke(app, ["test", str(checkpoint), "--data", str(pairs), "--points", "200",
                                 "--adapt", "2", "--refine-pose", "icp", "--out", str(out)])
    assert result.exit_code == 0, result.output
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["adaptation"]["steps"] == 2 and saved["adaptation"]["reset"] == "pair"
    assert saved["pose_refinement"]["method"] == "icp"
    assert saved["pose_refinement"]["static_fraction"] == PoseRefinementSettings().static_fraction
    assert saved["seconds_per_pair"] > 0
    assert "adapt 2" in result.output and "icp" in result.output


def test_test_records_the_nearer_static_rule(checkpoint, pairs, tmp_path):
    out = tmp_path / "t"
    result = runner.invoke(app, ["test", str(checkpoint), "--data", str(pairs), "--points", "200", "--limit", "1",
                                 "--refine-pose", "icp", "--static-rule", "nearer", "--out", str(out)])
    assert result.exit_code == 0, result.output
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["pose_refinement"]["static_rule"].endswith("then every point the refined rigid flow carries nearer pc2")
    assert saved["name"].endswith("icp keep q=0.3, nearer")


@pytest.mark.parametrize("extra, words", [
    (["--baseline", "icp", "--adapt", "2"], "--adapt"),
    (["--baseline", "zero", "--refine-pose", "icp"], "--refine-pose"),
    (["--refine-pose", "nope"], "--refine-pose"),
    (["--adapt", "-1"], "--adapt"),
    (["--static-rule", "nearer"], "--static-rule"),
    (["--refine-pose", "icp", "--static-rule", "nope"], "--static-rule"),
])
def test_test_refuses_options_it_cannot_apply(checkpoint, pairs, tmp_path, extra, words):
    args = ["test", *([] if "--baseline" in extra else [str(checkpoint)]), "--data", str(pairs), *extra,
            "--out", str(tmp_path / "t")]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert words in result.output
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize("command", ["test", "predict"])
def test_refine_pose_refuses_a_total_flow_model(tiny_checkpoint, pairs, tmp_path, command):
    total = tiny_checkpoint(tmp_path / "total.ckpt", variant="total")
    out = tmp_path / ("t" if command == "test" else "p.h5")
    result = runner.invoke(app, [command, str(total), "--data", str(pairs), "--refine-pose", "icp", "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert result.output.startswith("error: ") and result.output.strip().count("\n") == 0
    assert "total-flow model" in result.output and not out.exists()


def test_predict_with_both_options_changes_the_prediction(checkpoint, pairs, tmp_path):
    outputs = {}
    for name, extra in (("plain", []), ("options", ["--adapt", "2", "--refine-pose", "icp"])):
        out = tmp_path / f"{name}.h5"
        result = runner.invoke(app, ["predict", str(checkpoint), "--data", str(pairs), "--points", "200",
                                     "--out", str(out), *extra])
        assert result.exit_code == 0, result.output
        with h5py.File(out) as f:
            outputs[name] = {k: f["pairs"][k]["flow_pred"][()] for k in f["pairs"]}
    assert len(outputs["plain"]) == 3
    assert any(not np.allclose(outputs["plain"][k], outputs["options"][k]) for k in outputs["plain"])
