"""KITTI disparity + flow -> index-aligned point clouds in the HPL frame (docs/DATA_SPEC.md §C3).

The published protocol (HPLFlowNet's KITTI preprocessing) back-projects with each scene's
``P_rect_02`` and a 0.54 m baseline: ``Z = f·B / (d + 1e-5)``,
``x = (u·(Z + P23) − P02·Z − P03) / f`` (y likewise with row 1), which inverts ``P`` exactly
and lands in (approximately) the rectified camera-0 frame, then flips x and y into HPL.
pc2 uses the flowed pixel (u + fu, v + fv) and ``disp_occ_1`` (disparity at t+1 warped to t).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.data_prep.camera import backproject_hpl
from egoflow.data_prep.errors import DataFormatError

PUBLISHED_BASELINE_M = 0.54  # the protocol's value; the true colour baseline is ≈ 0.5327 m
DISPARITY_EPS = 1e-5         # the protocol adds it to every disparity before dividing


@dataclass(frozen=True)
class RectifiedCamera:
    """The terms of ``P_rect_02`` the back-projection uses."""

    focal: float
    cx: float
    cy: float
    p03: float
    p13: float
    p23: float

    @classmethod
    def from_projection(cls, proj: np.ndarray, path: str | os.PathLike | None = None) -> RectifiedCamera:
        """Check ``P`` has the rectified form [[f, 0, cx, a], [0, f, cy, b], [0, 0, 1, c]]."""
        proj = np.asarray(proj, dtype=np.float64)
        if proj.shape != (3, 4) or not np.isfinite(proj).all():
            raise DataFormatError(path, f"P_rect_02 must be 12 finite numbers, got shape {proj.shape}")
        focal = proj[0, 0]
        rectified = (focal > 0 and proj[1, 1] == focal and proj[0, 1] == 0 and proj[1, 0] == 0
                     and np.array_equal(proj[2, :3], [0.0, 0.0, 1.0]))
        if not rectified:
            raise DataFormatError(path, "P_rect_02 is not a rectified projection "
                                        f"[[f,0,cx,·],[0,f,cy,·],[0,0,1,·]]: {proj.tolist()}")
        return cls(focal, proj[0, 2], proj[1, 2], proj[0, 3], proj[1, 3], proj[2, 3])

    def backproject(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixels (u right, v down) at the given depth -> (N, 3) HPL points, in the dtype of `depth`."""
        return backproject_hpl(u, v, depth, self.focal, self.cx, self.cy, (self.p03, self.p13, self.p23))


def depth_from_disparity(disparity: np.ndarray, focal: float, baseline: float) -> np.ndarray:
    """Depth in metres as the protocol computes it, in the dtype of `disparity` (float32 or float64)."""
    disparity = np.asarray(disparity)
    return disparity.dtype.type(focal * baseline) / (disparity + disparity.dtype.type(DISPARITY_EPS))


@dataclass
class ScenePoints:
    """The points of one scene that pass the protocol's mask, in row-major pixel order."""

    pc1: np.ndarray      # (N, 3) float32, HPL
    flow: np.ndarray     # (N, 3) float32, pc2 - pc1
    pc2: np.ndarray      # (N, 3) float32, exactly pc1 + flow (what a reader of the store gets back)
    pixels: np.ndarray   # (N,) int64 flat pixel index (row * W + col) of each point
    valid_pixels: int    # pixels with valid disparity at t and t+1 and valid flow (before the depth cut)


def scene_points(
    disp0: np.ndarray, valid0: np.ndarray,
    disp1: np.ndarray, valid1: np.ndarray,
    flow: np.ndarray, flow_valid: np.ndarray,
    camera: RectifiedCamera,
    *, baseline: float = PUBLISHED_BASELINE_M, max_depth: float = MAX_DEPTH_M,
) -> ScenePoints:
    """Back-project the pixels valid in all three maps and keep depth < max_depth in both clouds.

    Computed in float32, the stored precision (within ~10 µm of a float64 evaluation, far below
    the data's 1/256 px quantisation); the depth cut is applied to the stored values, so it holds
    exactly for what a reader of the file sees.
    """
    width = disp0.shape[1]
    pixels = np.flatnonzero(valid0 & valid1 & flow_valid)
    rows, cols = np.divmod(pixels, width)
    u, v = cols.astype(np.float32), rows.astype(np.float32)
    flow_uv = np.take(flow.reshape(-1, 2), pixels, axis=0).astype(np.float32, copy=False)  # take: see select_rows
    depth0 = depth_from_disparity(disp0.reshape(-1)[pixels].astype(np.float32, copy=False), camera.focal, baseline)
    depth1 = depth_from_disparity(disp1.reshape(-1)[pixels].astype(np.float32, copy=False), camera.focal, baseline)
    pc1 = camera.backproject(u, v, depth0)
    pc2 = camera.backproject(u + flow_uv[:, 0], v + flow_uv[:, 1], depth1)
    flow3 = pc2 - pc1
    pc2 = pc1 + flow3  # what a reader of the store gets back, bit for bit
    near = (pc1[:, 2] < max_depth) & (pc2[:, 2] < max_depth)
    if near.all():
        return ScenePoints(pc1, flow3, pc2, pixels, int(pixels.size))
    kept = np.flatnonzero(near)
    return ScenePoints(*(select_rows(a, kept) for a in (pc1, flow3, pc2, pixels)), int(pixels.size))


def select_rows(array: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``array[index]`` for a mask or integer index along the first axis.

    ``np.take`` / ``np.compress`` copy whole rows; numpy's generic fancy indexing of an (N, 3)
    array goes element by element and was 5-9x slower on ~400k points (measured).
    """
    if index.dtype == np.bool_:
        return np.compress(index, array, axis=0)
    return np.take(array, index, axis=0)
