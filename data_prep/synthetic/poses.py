"""Rigid transforms and the camera conventions of the synthetic worlds.

World: Blender style, z up, metres. Cameras are camera-to-world 4x4 matrices in
Blender camera axes (x right, y up, z backward), as FlyingThings3D's
``camera_data.txt`` stores them (docs/DATA_SPEC.md §B2).
"""

from __future__ import annotations

import numpy as np

from egoflow.data_prep import camera

# The frame flips of egoflow.data_prep.camera as (3, 3) matrices (each its own inverse): Blender camera axes ->
# OpenCV, Blender -> HPL (N of docs/DATA_SPEC.md §B5), OpenCV -> HPL (S of docs/DESIGN.md).
BL_TO_CV = camera.flip_matrix(camera.BL_TO_CV)
BL_TO_HPL = camera.flip_matrix(camera.BL_TO_HPL)
CV_TO_HPL = camera.flip_matrix(camera.CV_TO_HPL)
# A camera looking along world +y with world +z up (the real camera_data sample's orientation).
LOOK_ALONG_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation about the world z (up) axis."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_about(rotvec) -> np.ndarray:
    """Rotation by |rotvec| radians about the axis rotvec (Rodrigues); the identity for a zero vector."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return np.eye(3)
    k = rotvec / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * (cross @ cross)


def rigid(rotation: np.ndarray, translation) -> np.ndarray:
    """4x4 homogeneous matrix [R | t]."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def translation(offset) -> np.ndarray:
    return rigid(np.eye(3), offset)


def invert(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform, without a general matrix inverse."""
    r, t = transform[:3, :3], transform[:3, 3]
    return rigid(r.T, -r.T @ t)


def camera_to_world(yaw_rad: float, position) -> np.ndarray:
    """Left camera: yawed about world z from the look-along-+y orientation, placed at ``position``."""
    return rigid(rot_z(yaw_rad) @ LOOK_ALONG_Y, position)


def right_camera(left_c2w: np.ndarray, baseline: float) -> np.ndarray:
    """Right camera = left · translation(baseline, 0, 0) (local +x)."""
    return left_c2w @ translation((baseline, 0.0, 0.0))


def relative_pose_hpl(c2w_1: np.ndarray, c2w_2: np.ndarray) -> np.ndarray:
    """Pose T mapping points of camera 1 to camera 2, in HPL axes (docs/DATA_SPEC.md §B5).

    In Blender camera axes R_rel = R2ᵀR1 and t_rel = R2ᵀ(t1 − t2); in HPL axes
    R_H = N R_rel N and t_H = N t_rel with N = diag(−1, 1, −1).
    """
    r1, t1 = c2w_1[:3, :3], c2w_1[:3, 3]
    r2, t2 = c2w_2[:3, :3], c2w_2[:3, 3]
    r_rel = r2.T @ r1
    t_rel = r2.T @ (t1 - t2)
    return rigid(BL_TO_HPL @ r_rel @ BL_TO_HPL, BL_TO_HPL @ t_rel)


def rows_times(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``points @ matrix`` for (..., 3) rows and a 3x3 matrix.

    einsum, because numpy's BLAS path for a tall (n, 3) @ (3, 3) product is pathologically
    slow here (measured ~10x slower than einsum on 518k rows)."""
    return np.einsum("...i,ij->...j", points, matrix)


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (..., 3) points."""
    return rows_times(points, transform[:3, :3].T) + transform[:3, 3]
