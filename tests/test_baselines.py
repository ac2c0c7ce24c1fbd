"""Zero-flow and ICP baselines."""

import math

import torch

from egoflow.baselines import icp_flow, zero_flow


def test_icp_recovers_a_rigid_motion():
    g = torch.Generator().manual_seed(0)
    pc1 = torch.rand(1, 2000, 3, generator=g) * torch.tensor([10.0, 3.0, 20.0])
    a = math.radians(3)
    R = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    t = torch.tensor([0.2, 0.0, -0.5])
    pc2 = pc1 @ R.T + t
    out = icp_flow(pc1, pc2)
    assert (out.flow - (pc2 - pc1)).norm(dim=-1).max().item() < 1e-3
    torch.testing.assert_close(out.pose[0, :3, :3], R, atol=1e-4, rtol=0)


def test_zero_flow():
    pc = torch.rand(2, 10, 3)
    out = zero_flow(pc, pc)
    assert out.flow.abs().sum() == 0 and out.pose.shape == (2, 4, 4)
