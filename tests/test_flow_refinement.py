"""The per-pair flow refinement (egoflow.flow_refinement): against a dense-distance twin, on pairs whose answer
is known, in the harness without ground truth, and on the command line."""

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
from egoflow.flow_refinement import FlowRefinementSettings, flow_refined_predictor, neighbour_pairs, \
    refine_flow, refinement_loss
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
    return write_pairs(tmp_path_factory.mktemp("pairs") / "pairs.h5", pairs=2, points=300)


def _refine_flow_naive(pc1, pc2, flow, settings):
    """The same optimisation with a dense distance matrix and brute-force neighbours."""
    points, targets = torch.from_numpy(pc1), torch.from_numpy(pc2)
    own = torch.cdist(points, points)
    own.fill_diagonal_(math.inf)
    near = own.topk(settings.neighbours, largest=False).indices
    pairs = torch.stack([torch.arange(len(pc1)).repeat_interleave(settings.neighbours), near.reshape(-1)], 1)
    refined = torch.tensor(flow, requires_grad=True)
    optimizer = torch.optim.Adam([refined], lr=settings.lr)
    for _ in range(settings.steps):
        ends = points + refined
        nearest = torch.cdist(ends.detach(), targets).argmin(dim=1)
        loss = (ends - targets[nearest]).norm(dim=1).mean() + settings.smoothness * \
            (refined[pairs[:, 0]] - refined[pairs[:, 1]]).norm(dim=1).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return refined.detach().numpy()


def _blob(n=400, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 3)) * [2.0, 1.0, 3.0] + [0, 0, 6]


def test_refine_flow_matches_its_dense_twin():
    rng = np.random.default_rng(1)
    pc1 = _blob(300)
    pc2 = pc1 + [0.1, 0.0, 0.05] + rng.normal(0, 0.01, pc1.shape)
    start = rng.normal(0, 0.05, pc1.shape)
    settings = FlowRefinementSettings(steps=20, lr=0.02, smoothness=2.0, neighbours=5)
    np.testing.assert_allclose(refine_flow(pc1, pc2, start, settings), _refine_flow_naive(pc1, pc2, start, settings),
                               atol=1e-9)


def test_neighbour_pairs_are_the_nearest_other_points_even_among_duplicates():
    points = _blob(200, seed=2)
    points[10] = points[11]  # a duplicate: its own index need not come first
    pairs = neighbour_pairs(points, 4)
    assert pairs.shape == (800, 2) and not (pairs[:, 0] == pairs[:, 1]).any()
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    expected = np.sort(d, axis=1)[:, :4]
    found = np.sort(d[pairs[:, 0], pairs[:, 1]].reshape(200, 4), axis=1)
    np.testing.assert_allclose(found, expected)
    assert len(neighbour_pairs(points[:1], 4)) == 0
    assert neighbour_pairs(points[:3], 8).shape == (6, 2)  # fewer points than neighbours


def test_the_true_flow_of_a_rigid_pair_stays_and_a_perturbed_one_moves_back():
    pc1 = _blob(500, seed=3)
    truth = np.tile([0.15, -0.05, 0.2], (len(pc1), 1))
    pc2 = pc1 + truth
    settings = FlowRefinementSettings(steps=100)
    np.testing.assert_allclose(refine_flow(pc1, pc2, truth, settings), truth, atol=1e-12)
    start = truth + np.random.default_rng(4).normal(0, 0.05, pc1.shape)
    before = np.linalg.norm(start - truth, axis=1).mean()
    after = np.linalg.norm(refine_flow(pc1, pc2, start, settings) - truth, axis=1).mean()
    assert after < 0.3 * before


def test_smoothness_carries_a_hidden_part_of_an_object_with_the_rest():
    """A box moves 0.3 m; pc2 lacks the back half of it (occluded). With smoothness, the hidden half's flow
    follows the visible half; without, the hidden points stay wherever the data term leaves them."""
    rng = np.random.default_rng(5)
    box = rng.uniform([-0.5, -0.5, 5], [0.5, 0.5, 6], size=(600, 3))
    move = np.array([0.3, 0.0, 0.0])
    pc1, pc2 = box, (box + move)[box[:, 2] < 5.5]
    start = np.tile(move, (len(box), 1)) + rng.normal(0, 0.08, box.shape)
    hidden = box[:, 2] >= 5.5
    errors = {}
    for smoothness in (0.0, 5.0):
        refined = refine_flow(pc1, pc2, start, FlowRefinementSettings(steps=100, smoothness=smoothness))
        errors[smoothness] = np.linalg.norm(refined[hidden] - move, axis=1).mean()
    assert errors[5.0] < 0.5 * errors[0.0]


def test_refinement_loss_is_the_mean_gap_plus_the_weighted_neighbour_term():
    ends = torch.tensor([[0.0, 0, 0], [1, 0, 0]])
    targets = torch.tensor([[0.0, 3, 4], [1, 0, 0]])
    flow = torch.tensor([[0.0, 0, 0], [0, 2, 0]])
    pairs = torch.tensor([[0, 1], [1, 0]])
    assert float(refinement_loss(ends, targets, flow, pairs, 0.0)) == pytest.approx(2.5)
    assert float(refinement_loss(ends, targets, flow, pairs, 0.5)) == pytest.approx(2.5 + 0.5 * 2.0)


@pytest.mark.parametrize("field, value", [("steps", 0), ("lr", 0.0), ("smoothness", -1.0), ("neighbours", 0)])
def test_settings_refuse_values_that_cannot_work(field, value):
    with pytest.raises(ValueError, match=field):
        FlowRefinementSettings(**{"steps": 5, field: value})


def test_ground_truth_never_reaches_the_refinement(checkpoint, pairs):
    loaded = load_network(checkpoint)
    samples = list(eval_dataset([pairs], 200, MAX_DEPTH_M, seed=0))
    predict = flow_refined_predictor(network_predictor(loaded, None), FlowRefinementSettings(steps=5))
    true = evaluate("a", predict, samples, progress=False, keep=None)
    bad = evaluate("b", predict, poisoned(samples), progress=False, keep=None)
    plain = evaluate("c", network_predictor(loaded, None), samples, progress=False, keep=None)
    for pair_id, p in true.predictions.items():
        assert np.array_equal(p.flow, bad.predictions[pair_id].flow)
        assert np.array_equal(p.pose, plain.predictions[pair_id].pose)  # the pose is the network's
        assert not np.allclose(p.flow, plain.predictions[pair_id].flow)
    assert true.means["EPE3D"] != bad.means["EPE3D"]


def test_test_records_the_flow_refinement(checkpoint, pairs, tmp_path):
    out = tmp_path / "t"
    result = runner.invoke(app, ["test", str(checkpoint), "--data", str(pairs), "--points", "200", "--limit", "1",
                                 "--refine-pose", "icp", "--refine-flow", "3", "--out", str(out)])
    assert result.exit_code == 0, result.output
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["flow_refinement"] == FlowRefinementSettings(steps=3).as_dict()
    assert saved["name"].endswith("icp keep q=0.3, refine flow 3")


def test_test_refuses_a_flow_refinement_of_no_steps(checkpoint, pairs, tmp_path):
    result = runner.invoke(app, ["test", str(checkpoint), "--data", str(pairs), "--refine-flow", "0",
                                 "--out", str(tmp_path / "t")])
    assert result.exit_code == 2, result.output
    assert "--refine-flow" in result.output and not (tmp_path / "t").exists()


def test_a_baseline_takes_the_flow_refinement(pairs, tmp_path):
    """ICP's flow refined: what the refinement does without the network's start."""
    scores = {}
    for name, extra in (("plain", []), ("refined", ["--refine-flow", "20"])):
        out = tmp_path / name
        result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(pairs), "--points", "200",
                                     "--out", str(out), *extra])
        assert result.exit_code == 0, result.output
        scores[name] = json.loads((out / "metrics.json").read_text())
    assert scores["refined"]["flow_refinement"]["steps"] == 20 and "flow_refinement" not in scores["plain"]
    assert scores["refined"]["name"] == "zero, refine flow 20"
    assert scores["refined"]["metrics"]["EPE3D"] < scores["plain"]["metrics"]["EPE3D"]


@pytest.mark.parametrize("variant", ["decomposed", "total"])
def test_predict_refines_the_flow_of_either_model_and_keeps_its_pose(tiny_checkpoint, pairs, tmp_path, variant):
    ckpt = tiny_checkpoint(tmp_path / f"{variant}.ckpt", variant=variant)
    outputs = {}
    for name, extra in (("plain", []), ("refined", ["--refine-flow", "5"])):
        out = tmp_path / f"{name}.h5"
        result = runner.invoke(app, ["predict", str(ckpt), "--data", str(pairs), "--points", "200",
                                     "--out", str(out), *extra])
        assert result.exit_code == 0, result.output
        with h5py.File(out) as f:
            outputs[name] = {k: {field: f["pairs"][k][field][()] for field in f["pairs"][k]} for k in f["pairs"]}
    for pair_id, plain in outputs["plain"].items():
        refined = outputs["refined"][pair_id]
        assert ("pose_pred" in plain) == (variant == "decomposed")
        assert not np.allclose(plain["flow_pred"], refined["flow_pred"])
        for field in set(plain) - {"flow_pred"}:
            if field.startswith("pose"):
                np.testing.assert_array_equal(plain[field], refined[field])
