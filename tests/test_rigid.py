"""egoflow.data_prep.rigid: the rotation angle of known rotations, also where rounding takes the cosine past ±1."""

from __future__ import annotations

import numpy as np
import pytest

from egoflow.data_prep.rigid import rotation_angle_and_translation, rotation_angle_deg


def axis_angle(axis, degrees: float) -> np.ndarray:
    """Rodrigues' formula: the rotation by ``degrees`` about ``axis``."""
    k = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    theta = np.radians(degrees)
    return np.eye(3) + np.sin(theta) * cross + (1 - np.cos(theta)) * cross @ cross


@pytest.mark.parametrize("degrees", [0.0, 0.01, 1.0, 37.5, 90.0, 179.0])
@pytest.mark.parametrize("axis", [(0, 0, 1), (1, 0, 0), (0.3, -1.2, 0.7)])
def test_the_angle_of_a_rotation_about_any_axis(axis, degrees):
    assert rotation_angle_deg(axis_angle(axis, degrees)) == pytest.approx(degrees, abs=1e-6)


def test_a_rotation_and_its_inverse_turn_by_the_same_angle():
    rotation = axis_angle((1, 2, 3), 25.0)
    assert rotation_angle_deg(rotation.T) == pytest.approx(25.0)
    assert rotation_angle_deg(rotation.T @ axis_angle((1, 2, 3), 40.0)) == pytest.approx(15.0)


@pytest.mark.parametrize("rotation, degrees", [
    (np.eye(3) * (1 + 1e-15), 0.0),                         # the identity, its trace rounded above 3
    (np.diag([1.0, -1.0, -1.0]) * (1 + 1e-15), 180.0),      # a half turn, its trace rounded below -1
])
def test_rounding_past_the_ends_gives_the_end_not_nan(rotation, degrees):
    assert abs((np.trace(rotation) - 1) / 2) > 1  # unclamped, arccos would be NaN
    assert rotation_angle_deg(rotation) == degrees


def test_angle_and_translation_of_a_transform():
    pose = np.eye(4)
    pose[:3, :3] = axis_angle((0, 1, 0), 12.0)
    pose[:3, 3] = [3.0, 0.0, -4.0]
    angle, length = rotation_angle_and_translation(pose)
    assert angle == pytest.approx(12.0) and length == pytest.approx(5.0)
