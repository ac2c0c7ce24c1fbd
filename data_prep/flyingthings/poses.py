"""Relative camera poses from camera_data.txt matrices, in the HPL frame (docs/DATA_SPEC.md §B5).

camera_data.txt holds camera-to-world matrices in Blender camera axes (x right, y up, z backward).
A static point seen at p1 (camera 1) is at p2 = R_rel p1 + t_rel (camera 2) with
R_rel = R2ᵀ R1 and t_rel = R2ᵀ (t1 − t2). The HPL frame is N·BL with N = diag(−1, 1, −1).
"""

from __future__ import annotations

import numpy as np

from egoflow.data_prep import camera

# BL -> HPL (x left, y up, z forward) and BL -> CV (x right, y down, z forward), as 4x4 maps.
BL_TO_HPL = camera.flip_matrix(camera.BL_TO_HPL, homogeneous=True)
BL_TO_CV = camera.flip_matrix(camera.BL_TO_CV, homogeneous=True)


def relative_pose_bl(cam1_to_world: np.ndarray, cam2_to_world: np.ndarray) -> np.ndarray:
    """4x4 T = [R2ᵀR1 | R2ᵀ(t1 − t2)], i.e. inv(T2)·T1, mapping camera-1 to camera-2 coordinates."""
    r1, t1 = cam1_to_world[:3, :3], cam1_to_world[:3, 3]
    r2, t2 = cam2_to_world[:3, :3], cam2_to_world[:3, 3]
    pose = np.eye(4)
    pose[:3, :3] = r2.T @ r1
    pose[:3, 3] = r2.T @ (t1 - t2)
    return pose


def change_frame(pose: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """The same rigid motion in the frame p' = axes·p (axes is a diagonal ±1 4x4, its own inverse)."""
    return axes @ pose @ axes


def relative_pose_hpl(cam1_to_world: np.ndarray, cam2_to_world: np.ndarray) -> np.ndarray:
    """The ground-truth pose stored with a pair: N·(inv(T2)·T1)·N."""
    return change_frame(relative_pose_bl(cam1_to_world, cam2_to_world), BL_TO_HPL)


def pose_alternatives(cam1_to_world: np.ndarray, cam2_to_world: np.ndarray) -> dict[str, np.ndarray]:
    """The chosen convention and the plausible wrong ones the §B6 self-check compares it against."""
    bl = relative_pose_bl(cam1_to_world, cam2_to_world)
    # Reading the matrices as world-to-camera: p_cam = W·p_world, so p2 = W2·inv(W1)·p1.
    as_world_to_camera = cam2_to_world @ np.linalg.inv(cam1_to_world)
    return {
        "camera-to-world, N = diag(-1,1,-1) (chosen)": change_frame(bl, BL_TO_HPL),
        "no axis conjugation": bl,
        "world-to-camera reading": change_frame(as_world_to_camera, BL_TO_HPL),
        "inverse direction": change_frame(np.linalg.inv(bl), BL_TO_HPL),
        "C = diag(1,-1,-1) instead of N": change_frame(bl, BL_TO_CV),
    }


def rig_errors(left: np.ndarray, right: np.ndarray, baseline: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Per frame of stacked (K, 4, 4) camera_data matrices: max |inv(L)·R − translation(baseline, 0, 0)|
    and max |RᵀR − I| of the left rotation (§B6)."""
    expected = np.eye(4)
    expected[0, 3] = baseline
    offset = np.abs(np.linalg.inv(left) @ right - expected).max(axis=(-2, -1))
    rotation = left[..., :3, :3]
    orthonormal = np.abs(np.swapaxes(rotation, -1, -2) @ rotation - np.eye(3)).max(axis=(-2, -1))
    return offset, orthonormal
