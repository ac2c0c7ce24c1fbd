"""How far a rigid motion moves: the rotation angle of a (3, 3) rotation and the translation length of a
(4, 4) transform, as the converters' reports, the store check, the figures and the command line print them.

egoflow's rotation error ROE (:func:`egoflow.metrics.rotation_error_deg`) is the same angle between two
rotations, computed on tensors by roma.
"""

from __future__ import annotations

import numpy as np


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """The angle in degrees by which the (3, 3) rotation turns: arccos((tr R - 1) / 2).

    The cosine is clamped to [-1, 1]: rounding takes it just past ±1 near the identity and near a
    half turn, where arccos would give NaN instead of 0° or 180°."""
    cos = np.clip((np.trace(np.asarray(rotation)[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)))


def rotation_angle_and_translation(pose: np.ndarray) -> tuple[float, float]:
    """Rotation angle in degrees and translation length of a rigid (4, 4) transform."""
    pose = np.asarray(pose)
    return rotation_angle_deg(pose[:3, :3]), float(np.linalg.norm(pose[:3, 3]))
