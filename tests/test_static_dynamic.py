"""Static and dynamic metrics: points split by whether their true flow is the true pose's rigid flow."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow import metrics
from egoflow.evaluation.harness import evaluate
from poses import yaw_pose

runner = CliRunner()


def _pair(seed: int, offsets: np.ndarray, yaw: float, t) -> dict:
    """pc1, a true pose, true flow = its rigid flow + ``offsets`` (N, 3), a prediction with known errors."""
    rng = np.random.default_rng(seed)
    n = len(offsets)
    pc1 = rng.uniform([-4, -1, 2], [4, 1, 20], (n, 3))
    pose = yaw_pose(yaw, t)
    flow_gt = pc1 @ pose[:3, :3].T + pose[:3, 3] - pc1 + offsets
    # in turn well within, near and beyond Acc3D relax's 0.1 m (the true flows are shorter than 6 m)
    errors = np.resize([0.02, 0.08, 0.15, 0.6], n)[:, None] * _unit(rng.normal(size=(n, 3)))
    return {"pc1": pc1, "pose": pose, "flow_gt": flow_gt, "flow_pred": flow_gt + errors}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _by_hand(pair: dict) -> dict:
    """The class metrics of one pair, computed with numpy alone."""
    pc1, pose, gt, pred = pair["pc1"], pair["pose"], pair["flow_gt"], pair["flow_pred"]
    rigid = (pose[:3, :3] - np.eye(3)) @ pc1.T + pose[:3, 3:4]
    static = np.linalg.norm(gt - rigid.T, axis=1) < 0.05
    out = {}
    for name, members in (("static", static), ("dynamic", ~static)):
        if members.any():
            error = np.linalg.norm(pred[members] - gt[members], axis=1)
            relative = error / (np.linalg.norm(gt[members], axis=1) + 1e-4)
            out[f"EPE3D_{name}"] = error.mean()
            out[f"Acc3D_relax_{name}"] = ((error < 0.1) | (relative < 0.1)).mean()
    return out


def _offsets(n_static_near: int, n_static: int, n_dynamic: int, rng) -> np.ndarray:
    """Exactly rigid points, points 1-4 cm off the rigid flow (still static) and points 6 cm-1 m off."""
    near = rng.uniform(0.01, 0.04, (n_static_near, 1)) * _unit(rng.normal(size=(n_static_near, 3)))
    far = rng.uniform(0.06, 1.0, (n_dynamic, 1)) * _unit(rng.normal(size=(n_dynamic, 3)))
    return np.concatenate([np.zeros((n_static, 3)), near, far])


def _tensors(pair: dict, *names):
    return [torch.from_numpy(np.asarray(pair[name], dtype=np.float32)) for name in names]


def test_the_split_follows_the_rigid_flow_of_the_true_pose():
    rng = np.random.default_rng(3)
    pair = _pair(1, _offsets(7, 20, 13, rng), yaw=4.0, t=[0.2, -0.05, 0.8])
    pc1, gt, pose = _tensors(pair, "pc1", "flow_gt", "pose")
    assert metrics.static_points(pc1, gt, pose).tolist() == [True] * 27 + [False] * 13


@pytest.mark.parametrize("seed, split", [(0, (5, 30, 9)), (1, (0, 4, 40)), (2, (10, 25, 1))])
def test_class_metrics_equal_the_hand_computed_ones(seed, split):
    rng = np.random.default_rng(seed + 10)
    pair = _pair(seed, _offsets(*split, rng), yaw=2.0 + seed, t=[0.1 * seed, 0.0, -0.5])
    got = metrics.motion_class_metrics(*_tensors(pair, "pc1", "flow_pred", "flow_gt", "pose"))
    expected = _by_hand(pair)
    assert set(got) == set(expected) == {f"{m}_{c}" for m in ("EPE3D", "Acc3D_relax") for c in ("static", "dynamic")}
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-5, abs=1e-6), key
    for name in ("static", "dynamic") if split[2] >= 4 else ("static",):  # the errors straddle the threshold
        assert 0 < got[f"Acc3D_relax_{name}"] < 1


def _sample(pair: dict, pair_id: str, with_pose: bool = True) -> dict:
    pc1, gt, pose = _tensors(pair, "pc1", "flow_gt", "pose")
    return {"pair_id": pair_id, "pc1": pc1, "pc2": pc1 + gt, "flow": gt, "has_flow": torch.tensor(True),
            "has_pose": torch.tensor(with_pose), "pose": pose.double(), "has_proj": torch.tensor(False),
            "proj": torch.zeros(3, 4)}


def _replay(pairs: list[dict]):
    """A predictor that returns each pair's known prediction, in order."""
    flows = iter([torch.from_numpy(p["flow_pred"].astype(np.float32))[None] for p in pairs])
    return lambda pc1, pc2: (next(flows), None)


def test_data_set_class_means_average_over_the_pairs_that_have_the_class():
    rng = np.random.default_rng(7)
    pairs = [_pair(0, _offsets(4, 30, 12, rng), 3.0, [0.1, 0, -0.4]),
             _pair(1, _offsets(6, 40, 0, rng), 1.0, [0.0, 0.1, 0.6]),     # no dynamic point
             _pair(2, _offsets(3, 20, 17, rng), -2.0, [0.3, 0, 0.2])]
    result = evaluate("replay", _replay(pairs), [_sample(p, f"{i:07d}") for i, p in enumerate(pairs)], progress=False)
    hand = [_by_hand(p) for p in pairs]
    assert "EPE3D_dynamic" not in hand[1] and "EPE3D_dynamic" not in result.per_pair[1]
    for key in ("EPE3D_static", "Acc3D_relax_static"):
        assert result.means[key] == pytest.approx(np.mean([h[key] for h in hand]), rel=1e-5)
    for key in ("EPE3D_dynamic", "Acc3D_relax_dynamic"):
        assert result.means[key] == pytest.approx((hand[0][key] + hand[2][key]) / 2, rel=1e-5)
    for metric in ("EPE3D", "Acc3D_relax"):
        assert result.means[f"{metric}_mean_sd"] == pytest.approx(
            (result.means[f"{metric}_static"] + result.means[f"{metric}_dynamic"]) / 2, rel=1e-12)


def test_pairs_without_a_pose_have_no_class_metrics():
    rng = np.random.default_rng(8)
    pairs = [_pair(0, _offsets(4, 30, 12, rng), 3.0, [0.1, 0, -0.4]), _pair(1, _offsets(4, 30, 12, rng), 1.0, [0, 0, 1])]
    without = evaluate("replay", _replay(pairs), [_sample(p, str(i), with_pose=False) for i, p in enumerate(pairs)],
                       progress=False)
    assert not any("static" in k or "dynamic" in k for k in without.means)
    assert not any("static" in k or "dynamic" in k for row in without.per_pair for k in row)
    mixed = evaluate("replay", _replay(pairs), [_sample(pairs[0], "0", with_pose=False), _sample(pairs[1], "1")],
                     progress=False)
    assert mixed.means["EPE3D_static"] == pytest.approx(_by_hand(pairs[1])["EPE3D_static"], rel=1e-5)
    assert mixed.means["EPE3D"] == pytest.approx(np.mean([r["EPE3D"] for r in mixed.per_pair]))


def test_egoflow_test_reports_the_classes_where_pairs_have_a_pose(write_pairs, tmp_path):
    with_pose = write_pairs(tmp_path / "posed.h5", pairs=2, points=300)
    without = write_pairs(tmp_path / "plain.h5", pairs=2, points=300, with_pose=False)
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(with_pose), "--points", "all",
                                 "--out", str(tmp_path / "a")])
    assert result.exit_code == 0, result.output
    assert "static and dynamic points" in result.output and "no ground-truth pose" not in result.output
    scored = json.loads((tmp_path / "a" / "metrics.json").read_text())["metrics"]
    with open(tmp_path / "a" / "per_pair.csv") as file:
        rows = list(csv.DictReader(file))
    assert {"EPE3D_static", "EPE3D_dynamic", "EPE3D_mean_sd", "Acc3D_relax_mean_sd"} <= set(scored)
    assert scored["EPE3D_static"] == pytest.approx(np.mean([float(r["EPE3D_static"]) for r in rows]), rel=1e-6)
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(without), "--points", "all",
                                 "--out", str(tmp_path / "b")])
    assert result.exit_code == 0, result.output
    assert "static and dynamic points" not in result.output and "no ground-truth pose" in result.output
    scored = json.loads((tmp_path / "b" / "metrics.json").read_text())["metrics"]
    assert not any("static" in k or "dynamic" in k for k in scored)
    with open(tmp_path / "b" / "per_pair.csv") as file:
        assert not any("static" in k or "dynamic" in k for k in next(csv.reader(file)))
