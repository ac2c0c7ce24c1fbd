"""Loss terms against plain computations."""

import torch

from egoflow import losses


def test_end_point_error_is_mean_distance():
    pred = torch.zeros(2, 4, 3)
    gt = torch.zeros(2, 4, 3)
    gt[0, :, 0] = 3.0
    gt[1, :, 1] = 4.0
    assert losses.end_point_error(pred, gt).item() == 3.5


def test_nearest_neighbours_match_brute_force_with_chunks():
    g = torch.Generator().manual_seed(0)
    q, c = torch.rand(2, 37, 3, generator=g), torch.rand(2, 23, 3, generator=g)
    nn = losses.nearest_neighbours(q, c, chunk=5)
    for b in range(2):
        for i in range(37):
            d = ((c[b] - q[b, i]) ** 2).sum(-1)
            torch.testing.assert_close(nn[b, i], c[b, d.argmin()])


def test_self_supervised_terms_vanish_for_a_perfect_rigid_motion():
    g = torch.Generator().manual_seed(1)
    pc1 = torch.rand(1, 50, 3, generator=g) * 10
    flow = torch.tensor([0.3, 0.0, -0.2])
    pc2 = pc1 + flow
    warped = pc1 + flow
    nearest = losses.nearest_neighbours(warped, pc2)
    assert losses.nearest_neighbour_loss(warped, nearest).item() < 1e-6
    anchor = losses.anchor_points(warped, nearest)
    assert losses.cycle_loss(pc1, anchor, -flow.expand_as(pc1)).item() < 1e-6
    # a wrong backward flow is penalised by its size
    assert abs(losses.cycle_loss(pc1, anchor, torch.zeros_like(pc1)).item() - flow.norm().item()) < 1e-5


def test_rigid_loss_weights_rotation():
    e_pred, e_gt = torch.zeros(1, 3), torch.tensor([[0.1, 0.0, 0.0]])
    t_pred, t_gt = torch.zeros(1, 3), torch.tensor([[0.0, 0.2, 0.0]])
    value = losses.rigid_loss(e_pred, t_pred, e_gt, t_gt, w_rot=10.0).item()
    assert abs(value - (10 * 0.1 + 0.2)) < 1e-6


def test_mode_weights_follow_the_design_table():
    assert losses.MODE_WEIGHTS["full"].self_supervised is False
    assert losses.MODE_WEIGHTS["self"].supervised is False
    hybrid = losses.MODE_WEIGHTS["hybrid"]
    assert hybrid.supervised and hybrid.self_supervised and hybrid.rotation == 10.0
