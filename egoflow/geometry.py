"""Rigid poses, batched: Euler sxyz <-> rotation matrix, 4x4 composition and application.

Conventions (docs/DESIGN.md "Coordinate frame"): a pose ``T = [R | t]`` maps
coordinates of the first camera to the second, ``p2 = R p1 + t``; Euler angles are
static-axes x-y-z ("sxyz": ``R = Rz(e2) Ry(e1) Rx(e0)``), which is roma's lowercase
``"xyz"`` convention. Every function takes any number of leading batch dimensions.
"""

from __future__ import annotations

import roma
import torch
from torch import Tensor

EULER_CONVENTION = "xyz"  # roma: lowercase = static (extrinsic) axes = the reference's "sxyz"


def euler_to_matrix(euler: Tensor) -> Tensor:
    """(..., 3) Euler angles (radians, sxyz) -> (..., 3, 3) rotation matrices ``Rz(e2) Ry(e1) Rx(e0)``.

    The closed form with the products grouped as the reference groups them (golden README,
    "Euler angles") rather than roma's matrix product: the two differ by float32 ulps, and in the
    pose refinement an ulp of the rotation moves pc1 by an ulp, which moves the regenerated
    lattice's features by up to 1e-5. Written this way it equals the reference bit for bit
    (tests/test_geometry.py checks it against the golden matrices and against roma).
    """
    ci, cj, ck = torch.cos(euler).unbind(-1)
    si, sj, sk = torch.sin(euler).unbind(-1)
    rows = (cj * ck, sj * (si * ck) - ci * sk, sj * (ci * ck) + si * sk,
            cj * sk, sj * (si * sk) + ci * ck, sj * (ci * sk) - si * ck,
            -sj, cj * si, cj * ci)
    return torch.stack(rows, dim=-1).reshape(*euler.shape[:-1], 3, 3)


def matrix_to_euler(rotation: Tensor) -> Tensor:
    """(..., 3, 3) rotation matrices -> (..., 3) Euler angles (sxyz, middle angle in [-pi/2, pi/2])."""
    return roma.rotmat_to_euler(EULER_CONVENTION, rotation)


def make_pose(rotation: Tensor, translation: Tensor) -> Tensor:
    """(..., 3, 3) and (..., 3) -> (..., 4, 4) homogeneous pose."""
    batch = rotation.shape[:-2]
    bottom = torch.zeros(*batch, 1, 4, dtype=rotation.dtype, device=rotation.device)
    bottom[..., 0, 3] = 1
    top = torch.cat([rotation, translation.unsqueeze(-1)], dim=-1)
    return torch.cat([top, bottom], dim=-2)


def pose_from_euler(euler: Tensor, translation: Tensor) -> Tensor:
    """(..., 3) Euler angles and (..., 3) translation -> (..., 4, 4) pose."""
    return make_pose(euler_to_matrix(euler), translation)


def identity_pose(batch_size: int, *, dtype: torch.dtype = torch.float32,
                  device: torch.device | str | None = None) -> Tensor:
    """(B, 4, 4) identities."""
    return torch.eye(4, dtype=dtype, device=device).expand(batch_size, 4, 4).clone()


def rotation_of(pose: Tensor) -> Tensor:
    return pose[..., :3, :3]


def translation_of(pose: Tensor) -> Tensor:
    return pose[..., :3, 3]


def compose(later: Tensor, earlier: Tensor) -> Tensor:
    """The pose that applies ``earlier`` first, then ``later`` (``later @ earlier``)."""
    return later @ earlier


def apply_pose(pose: Tensor, points: Tensor) -> Tensor:
    """Move (B, N, 3) points by (B, 4, 4) poses: ``R p + t`` per point.

    Computed as ``R @ points^T`` (a (3, 3) x (3, N) product per sample), the order the
    reference uses, so that float32 results agree with it to the last bit where possible.
    """
    moved = rotation_of(pose) @ points.transpose(-1, -2)
    return moved.transpose(-1, -2) + translation_of(pose).unsqueeze(-2)
