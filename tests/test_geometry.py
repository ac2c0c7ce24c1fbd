"""Rotations and poses: golden Euler conversions of the reference, and identities of rigid motions."""

from __future__ import annotations

import math

import numpy as np
import roma
import torch

from egoflow import geometry


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_euler_to_matrix_matches_reference_float64(load_golden):
    g = load_golden("metrics.npz")
    ours = geometry.euler_to_matrix(torch.from_numpy(g["rigidity/euler"]).double())
    np.testing.assert_array_equal(ours.numpy(), g["rigidity/euler2mat_f64"])


def test_euler_to_matrix_matches_reference_float32(load_golden):
    g = load_golden("metrics.npz")
    ours = geometry.euler_to_matrix(torch.from_numpy(g["rigidity/euler"]))
    assert ours.dtype == torch.float32
    # Bit for bit: the refinement's regenerated lattices depend on the last bits of R p.
    np.testing.assert_array_equal(ours.numpy(), g["rigidity/euler2mat"])


def test_euler_to_matrix_agrees_with_roma():
    angles = torch.rand(64, 3, generator=torch.Generator().manual_seed(5), dtype=torch.float64) * 6 - 3
    torch.testing.assert_close(geometry.euler_to_matrix(angles), roma.euler_to_rotmat("xyz", angles),
                               rtol=0, atol=1e-14)


def test_matrix_to_euler_matches_reference(load_golden):
    g = load_golden("metrics.npz")
    mats = torch.from_numpy(g["rigidity/euler2mat"])
    ours = geometry.matrix_to_euler(mats)
    ref = g["rigidity/mat2euler"]
    # Away from gimbal lock the angles are well conditioned and must agree; near it (|cos e1| small)
    # only the rotation is determined, so compare the matrices they encode.
    well_conditioned = np.abs(np.cos(ref[:, 1])) > 1e-2
    assert well_conditioned.sum() >= len(ref) - 1
    np.testing.assert_allclose(ours.numpy()[well_conditioned], ref[well_conditioned], rtol=0, atol=1e-6)
    back = geometry.euler_to_matrix(ours.double()).numpy()
    np.testing.assert_allclose(back, mats.double().numpy(), rtol=0, atol=2e-6)
    assert np.all(np.abs(ours.numpy()[:, 1]) <= math.pi / 2 + 1e-6)


def test_euler_is_static_xyz_against_plain_products():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-math.pi, math.pi, size=(5, 3))
    angles[:, 1] /= 2
    expected = np.stack([_rz(c) @ _ry(b) @ _rx(a) for a, b, c in angles])
    ours = geometry.euler_to_matrix(torch.from_numpy(angles))
    np.testing.assert_allclose(ours.numpy(), expected, atol=1e-12)
    np.testing.assert_allclose(geometry.matrix_to_euler(ours).numpy(), angles, atol=1e-10)


def _random_poses(batch: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    euler = (torch.rand(batch, 3, generator=gen, dtype=torch.float64) - 0.5) * 2
    trans = torch.randn(batch, 3, generator=gen, dtype=torch.float64)
    return geometry.pose_from_euler(euler, trans)


def test_apply_and_compose_agree_with_homogeneous_coordinates():
    poses = _random_poses(3, 0)
    pts = torch.randn(3, 7, 3, dtype=torch.float64)
    homog = torch.cat([pts, torch.ones(3, 7, 1, dtype=torch.float64)], dim=-1)
    expected = (poses @ homog.transpose(1, 2)).transpose(1, 2)[..., :3]
    torch.testing.assert_close(geometry.apply_pose(poses, pts), expected)
    other = _random_poses(3, 1)
    torch.testing.assert_close(
        geometry.apply_pose(geometry.compose(other, poses), pts),
        geometry.apply_pose(other, geometry.apply_pose(poses, pts)),
    )


def invert_pose(pose: torch.Tensor) -> torch.Tensor:
    """Exact inverse of a rigid pose: ``[R^T | -R^T t]``."""
    rot_t = geometry.rotation_of(pose).transpose(-1, -2)
    return geometry.make_pose(rot_t, -(rot_t @ geometry.translation_of(pose).unsqueeze(-1)).squeeze(-1))


def test_inverse_and_ego_motion_flow():
    poses = _random_poses(4, 2)
    pts = torch.randn(4, 5, 3, dtype=torch.float64)
    eye = geometry.identity_pose(4, dtype=torch.float64)
    torch.testing.assert_close(geometry.compose(invert_pose(poses), poses), eye)
    rot, trans = geometry.rotation_of(poses), geometry.translation_of(poses)
    expected = torch.einsum("bij,bnj->bni", rot - torch.eye(3, dtype=torch.float64), pts) + trans[:, None]
    torch.testing.assert_close(geometry.apply_pose(poses, pts) - pts, expected)
    assert (geometry.apply_pose(eye, pts) - pts).abs().max() == 0


def test_gradients_flow_through_pose_parameters():
    euler = torch.tensor([[0.1, -0.2, 0.3]], dtype=torch.float64, requires_grad=True)
    trans = torch.tensor([[0.5, 0.0, -1.0]], dtype=torch.float64, requires_grad=True)
    pts = torch.randn(1, 4, 3, dtype=torch.float64)
    assert torch.autograd.gradcheck(
        lambda e, t: geometry.apply_pose(geometry.pose_from_euler(e, t), pts), (euler, trans))
