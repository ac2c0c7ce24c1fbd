"""The synthetic cameras (egoflow.data_prep.camera.Intrinsics), pixel rays and projection for Blender-axes
camera-to-world matrices."""

from __future__ import annotations

import numpy as np

from egoflow.data_prep.camera import Intrinsics
from egoflow.data_prep.synthetic.poses import BL_TO_CV, rows_times


# FlyingThings3D: the real 960x540 camera (docs/DATA_SPEC.md §A3) and the fast test size (§D2).
FT3D_FULL = Intrinsics(960, 540, 1050.0, 479.5, 269.5)
FT3D_SMALL = Intrinsics(96, 54, 105.0, 47.5, 26.5)
# KITTI: a typical P_rect_02 at full size, and the 320x96 crop that keeps f (§D3).
KITTI_FULL = Intrinsics(1242, 375, 721.5377, 609.5593, 172.854)
KITTI_SMALL = Intrinsics(320, 96, 721.5377, 160.0, 48.0)


def pixel_rays(intr: Intrinsics, c2w: np.ndarray) -> np.ndarray:
    """World directions (H·W, 3) of the pixel rays, scaled so that t along them is the CV depth."""
    u, v = intr.pixel_grid()
    x = (u.ravel() - intr.cx) / intr.focal
    y = (v.ravel() - intr.cy) / intr.focal
    cv = np.stack([x, y, np.ones_like(x)], axis=1)
    return rows_times(cv, (c2w[:3, :3] @ BL_TO_CV).T)


def world_to_cv(c2w: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World points (n, 3) in the OpenCV axes of the camera ``c2w``."""
    return rows_times(points - c2w[:3, 3], c2w[:3, :3] @ BL_TO_CV.T)


def cv_to_world(c2w: np.ndarray, cv_points: np.ndarray) -> np.ndarray:
    """OpenCV-axes points (n, 3) of the camera ``c2w`` in the world (the inverse of ``world_to_cv``)."""
    return rows_times(cv_points, (c2w[:3, :3] @ BL_TO_CV).T) + c2w[:3, 3]


def project(intr: Intrinsics, cv_points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, depth) of CV-frame points; u, v are meaningless where depth <= 0."""
    z = cv_points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.focal * cv_points[:, 0] / z + intr.cx
        v = intr.focal * cv_points[:, 1] / z + intr.cy
    return u, v, z
