"""`python -m egoflow.evaluation.pose_axes`: per-axis ego-motion errors against zero motion."""

import math

import numpy as np
import pytest

from egoflow.data.dataset import PairDataset
from egoflow.evaluation import pose_axes

from sampling import sampling


def _samples(path):
    pairs = PairDataset([path], sampling(num_points=64), train=False)
    return [pairs[i] for i in range(len(pairs))]


def test_an_oracle_has_no_error_and_zero_motion_scores_the_truth(tmp_path, write_pairs):
    samples = _samples(write_pairs(tmp_path / "pairs.h5", pairs=3, points=200))  # yaw 2, 3, 4 degrees

    def truth(pc1, pc2):
        return next(s["pose"].numpy() for s in samples if np.array_equal(s["pc1"].numpy(), pc1))

    oracle = {row.component: row for row in pose_axes.axis_errors(truth, samples)}
    assert all(row.error < 1e-6 for row in oracle.values())
    assert oracle["euler y"].correlation == pytest.approx(1.0)
    assert oracle["euler y"].zero_motion == pytest.approx(3.0, abs=1e-4)  # mean |yaw| in degrees
    assert oracle["t z"].zero_motion == pytest.approx(0.5, abs=1e-6)
    assert math.isnan(oracle["t z"].correlation)  # the same translation in every pair

    zero = {row.component: row for row in pose_axes.axis_errors(lambda pc1, pc2: np.eye(4), samples)}
    assert zero["euler y"].ratio == pytest.approx(1.0) and zero["t x"].error == pytest.approx(0.1, abs=1e-6)


def test_pairs_without_poses_are_an_error(tmp_path, write_pairs):
    samples = _samples(write_pairs(tmp_path / "nopose.h5", pairs=2, points=200, with_pose=False))
    with pytest.raises(ValueError, match="no pair with a ground-truth pose"):
        pose_axes.axis_errors(lambda pc1, pc2: np.eye(4), samples)


def test_the_command_prints_six_components(tmp_path, write_pairs, tiny_checkpoint, capsys):
    data = write_pairs(tmp_path / "pairs.h5", pairs=2, points=200)
    pose_axes.main([str(tiny_checkpoint(tmp_path / "tiny.ckpt")), str(data), "--points", "64"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith(("| t ", "| euler "))]
    assert [r.split("|")[1].split("[")[0].strip() for r in rows] == ["t x", "t y", "t z", "euler x", "euler y",
                                                                       "euler z"]
