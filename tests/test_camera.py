"""The one back-projection of pixels into the HPL frame, and the error type crossing processes."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from egoflow.data_prep.camera import CV_TO_HPL, Intrinsics, backproject_hpl
from egoflow.data_prep.errors import DataFormatError


def per_pixel_reference(u, v, depth, focal, cx, cy, offset):
    """One pixel at a time: solve P·[x, y, z, 1]ᵀ = w·[u, v, 1]ᵀ for the CV point at depth z, then flip."""
    proj = np.array([[focal, 0.0, cx, offset[0]], [0.0, focal, cy, offset[1]], [0.0, 0.0, 1.0, offset[2]]])
    points = []
    for ui, vi, zi in zip(u.tolist(), v.tolist(), depth.tolist()):
        w = zi + proj[2, 3]  # third row: w = z + P23
        x = (ui * w - proj[0, 2] * zi - proj[0, 3]) / proj[0, 0]
        y = (vi * w - proj[1, 2] * zi - proj[1, 3]) / proj[1, 1]
        points.append([-x, -y, zi])  # CV (x right, y down) -> HPL (x left, y up)
    return np.array(points)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (44.857, 0.2163, 0.002746)])
@pytest.mark.parametrize("dtype, atol", [(np.float64, 1e-9), (np.float32, 2e-5)])
def test_backprojection_matches_a_per_pixel_loop(offset, dtype, atol):
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 1242, 300).astype(dtype)
    v = rng.uniform(0, 375, 300).astype(dtype)
    depth = rng.uniform(0.5, 35.0, 300).astype(dtype)
    ours = backproject_hpl(u, v, depth, 721.5377, 609.5593, 172.854, offset)
    assert ours.dtype == dtype and ours.shape == (300, 3)
    expected = per_pixel_reference(u.astype(np.float64), v.astype(np.float64), depth.astype(np.float64),
                                   721.5377, 609.5593, 172.854, offset)
    np.testing.assert_allclose(ours, expected, rtol=0, atol=atol)


def test_backprojection_into_a_given_array_reprojects_to_its_pixels():
    camera = Intrinsics(96, 54, focal=105.0, cx=47.5, cy=26.5)
    u, v = (a.ravel() for a in camera.pixel_grid())
    depth = np.linspace(1.0, 30.0, u.size)
    out = np.zeros((u.size, 3))
    assert backproject_hpl(u, v, depth, camera.focal, camera.cx, camera.cy, out=out) is out
    uvw = (out * CV_TO_HPL) @ camera.proj()[:, :3].T  # P acts on the OpenCV axes
    np.testing.assert_allclose(uvw[:, :2] / uvw[:, 2:], np.c_[u, v], atol=1e-9)


def test_data_format_error_survives_pickling():
    err = DataFormatError("/data/subset/disparity/left/0000004.pfm", "truncated PFM: 10 of 20736 bytes")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is DataFormatError
    assert (back.path, back.problem, str(back)) == (err.path, err.problem, str(err))
    assert str(back) == "/data/subset/disparity/left/0000004.pfm: truncated PFM: 10 of 20736 bytes"
    pathless = pickle.loads(pickle.dumps(DataFormatError(None, "no input given")))
    assert (pathless.path, str(pathless)) == (None, "no input given")
