"""Zero-flow and ICP baselines; `test --baseline icp` and its settings."""

import json
from dataclasses import asdict, replace

import pytest
import torch
from typer.testing import CliRunner

from egoflow.baselines import ICPConfig, icp_flow, zero_flow
from egoflow.cli.app import app
from poses import yaw_pose

runner = CliRunner()


def _rigid_pair(seed: int = 0):
    """(pc1, pc2, R): 2000 random points and the same points moved by a 3° yaw and a 0.54 m shift."""
    g = torch.Generator().manual_seed(seed)
    pc1 = torch.rand(1, 2000, 3, generator=g) * torch.tensor([10.0, 3.0, 20.0])
    pose = torch.from_numpy(yaw_pose(3.0, [0.2, 0.0, -0.5])).float()
    return pc1, pc1 @ pose[:3, :3].T + pose[:3, 3], pose[:3, :3]


def test_icp_recovers_a_rigid_motion():
    pc1, pc2, R = _rigid_pair()
    out = icp_flow(pc1, pc2)
    assert (out.flow - (pc2 - pc1)).norm(dim=-1).max().item() < 1e-3
    torch.testing.assert_close(out.pose[0, :3, :3], R, atol=1e-4, rtol=0)


def test_zero_flow():
    pc = torch.rand(2, 10, 3)
    out = zero_flow(pc, pc)
    assert out.flow.abs().sum() == 0 and out.pose.shape == (2, 4, 4)


def test_the_iteration_cap_reaches_the_solver():
    pc1, pc2, _ = _rigid_pair()
    one = icp_flow(pc1, pc2, ICPConfig(max_iterations=1))
    full = icp_flow(pc1, pc2)
    error = lambda out: (out.flow - (pc2 - pc1)).norm(dim=-1).mean().item()  # noqa: E731
    assert error(full) < 1e-3 < error(one)


@pytest.mark.parametrize("bad", [{"downsampling_resolution": 0.0}, {"max_correspondence_distance": -1.0},
                                 {"max_iterations": 0}])
def test_impossible_settings_are_refused(bad):
    with pytest.raises(ValueError):
        ICPConfig(**bad)


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    data = tmp_path_factory.mktemp("icp") / "data"
    result = runner.invoke(app, ["prep", "synthetic", str(data), "--scenes", "flyingthings", "--pairs", "2",
                                 "--points", "400", "--val-fraction", "0.5", "--seed", "1"])
    assert result.exit_code == 0, result.output
    return data / "val.h5"


def test_test_baseline_icp_records_its_settings_and_uses_the_given_ones(pairs, tmp_path):
    runs = {}
    for name, options in (("default", []), ("given", ["--icp-voxel", "0.05", "--icp-iterations", "1"])):
        out = tmp_path / name
        result = runner.invoke(app, ["test", "--baseline", "icp", "--data", str(pairs), "--points", "300",
                                     "--out", str(out), *options])
        assert result.exit_code == 0, result.output
        runs[name] = json.loads((out / "metrics.json").read_text())
    assert runs["default"]["baseline_settings"] == asdict(ICPConfig())
    assert runs["given"]["baseline_settings"] == asdict(replace(ICPConfig(), downsampling_resolution=0.05,
                                                                max_iterations=1))
    # the same points scored, a different ICP: one iteration from the identity stops short of the default's pose
    assert runs["given"]["metrics"]["ROE"] != runs["default"]["metrics"]["ROE"]


@pytest.mark.parametrize("options", [["--baseline", "zero"], ["--baseline", "nsfp-fast"], ["pretrained:ft-hybrid-tiny"]])
def test_icp_options_need_the_icp_baseline(options, pairs, tmp_path):
    result = runner.invoke(app, ["test", *options, "--data", str(pairs), "--icp-voxel", "0.1",
                                 "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "needs --baseline icp" in result.output
    assert not (tmp_path / "out").exists()
