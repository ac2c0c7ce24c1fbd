"""Known rigid motions for the tests: a yaw about the camera's y axis and a translation."""

from __future__ import annotations

import math

import numpy as np


def yaw_pose(yaw_deg: float, t) -> np.ndarray:
    """(4, 4) float64 pose: rotation by ``yaw_deg`` degrees about y, then translation ``t``."""
    a = math.radians(yaw_deg)
    pose = np.eye(4)
    pose[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    pose[:3, 3] = t
    return pose
