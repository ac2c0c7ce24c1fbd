"""Ground removal: the published height rule, or a robustly fitted plane per scene (HPL frame, y up).

The published rule (HPLFlowNet's KITTI loader) drops a point when y < −1.4 m in both clouds;
the paper calls this "ground below 0.3 m" (the camera is ≈ 1.65 m above the road).
``--ground-plane H`` instead fits the road plane of each cloud and drops a point whose height
above it is below H in both clouds (points below the plane included), which follows the
camera's pitch and roll and a road that is not 1.65 m down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PUBLISHED_GROUND_Y = -1.4
PLANE_INLIER_M = 0.05           # RANSAC distance for the road plane (disparity noise is mm at these depths)
PLANE_MAX_TILT_DEG = 25.0       # a road plane's normal is within this of +y (up)
PLANE_HYPOTHESES = 256
PLANE_SCORE_POINTS = 4096       # hypotheses are scored on at most this many seeds
PLANE_CELL_M = 0.5              # seeds: the lowest point of each cell of this size in x and z
PLANE_MIN_POINTS = 50
PLANE_FIT_POINTS = 50000        # the plane is fitted on a random sample of at most this many points


def below_height(pc1: np.ndarray, pc2: np.ndarray, y: float = PUBLISHED_GROUND_Y) -> np.ndarray:
    """Ground mask of the published rule: y < threshold in pc1 and in pc2."""
    return (pc1[:, 1] < y) & (pc2[:, 1] < y)


@dataclass(frozen=True)
class Plane:
    """n·p + offset = 0 with unit normal n pointing up (n_y > 0): height(p) = n·p + offset."""

    normal: np.ndarray
    offset: float

    def height(self, points: np.ndarray) -> np.ndarray:
        n = self.normal  # per coordinate: see rigid_fit.residuals on BLAS with an inner size of 3
        return n[0] * points[:, 0] + n[1] * points[:, 1] + n[2] * points[:, 2] + self.offset


def _least_squares_plane(points: np.ndarray) -> Plane:
    centre = points.mean(axis=0)
    centred = points - centre
    _, vectors = np.linalg.eigh(centred.T @ centred)  # the normal: the direction of least spread
    normal = vectors[:, 0] if vectors[1, 0] >= 0 else -vectors[:, 0]
    return Plane(normal, float(-normal @ centre))


def lowest_per_cell(points: np.ndarray, cell: float = PLANE_CELL_M) -> np.ndarray:
    """The lowest point of each (x, z) cell: mostly road, or the foot of whatever stands on it."""
    cells = np.floor(points[:, [0, 2]] / cell).astype(np.int64)
    keys = (cells[:, 0] - cells[:, 0].min()) * (cells[:, 1].max() - cells[:, 1].min() + 1) + cells[:, 1]
    order = np.lexsort((points[:, 1], keys))
    _, first = np.unique(keys[order], return_index=True)
    return points[order[first]]


def fit_ground_plane(points: np.ndarray, *, seed: int = 0) -> Plane | None:
    """The road plane: RANSAC over the lowest point of each (x, z) cell for a roughly horizontal
    plane below the camera, then least squares on every point within PLANE_INLIER_M of it.

    Sampling the lowest points (not all points) keeps the road findable when walls, cars and
    box tops outnumber it. Works on a random sample of at most PLANE_FIT_POINTS points.
    Returns None when no such plane has PLANE_MIN_POINTS points.
    """
    rng = np.random.default_rng(seed)
    points = np.asarray(points)
    if len(points) > PLANE_FIT_POINTS:  # a random sample finds the same plane, much faster
        points = points[rng.integers(0, len(points), PLANE_FIT_POINTS)]
    points = points.astype(np.float64)
    below = points[points[:, 1] < 0.0]  # below the camera
    if len(below) < PLANE_MIN_POINTS:
        return None
    seeds = lowest_per_cell(below)
    if len(seeds) < 3:
        return None
    triples = seeds[rng.integers(0, len(seeds), size=(PLANE_HYPOTHESES, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    usable = lengths > 1e-9
    normals = normals[usable] / lengths[usable, None]
    normals *= np.where(normals[:, 1:2] < 0, -1.0, 1.0)  # orient up
    offsets = -np.einsum("ki,ki->k", normals, triples[usable, 0])
    level = normals[:, 1] >= np.cos(np.radians(PLANE_MAX_TILT_DEG))
    normals, offsets = normals[level], offsets[level]
    if len(normals) == 0:
        return None
    sample = seeds if len(seeds) <= PLANE_SCORE_POINTS else seeds[rng.choice(len(seeds), PLANE_SCORE_POINTS, replace=False)]
    support = (np.abs(sample @ normals.T + offsets) < PLANE_INLIER_M).sum(axis=0)
    best = int(np.argmax(support))
    plane = Plane(normals[best], float(offsets[best]))
    for _ in range(2):  # least-squares refinement on all points near the current plane
        inliers = below[np.abs(plane.height(below)) < PLANE_INLIER_M]
        if len(inliers) < PLANE_MIN_POINTS:
            return None
        plane = _least_squares_plane(inliers)
    return plane


def near_plane(pc1: np.ndarray, pc2: np.ndarray, height: float, *, seed: int = 0) -> np.ndarray | None:
    """Ground mask of the plane rule: height above each cloud's own road plane < `height` in both.

    None when a cloud has no road plane (the caller keeps every point and reports it).
    """
    planes = [fit_ground_plane(cloud, seed=seed) for cloud in (pc1, pc2)]
    if planes[0] is None or planes[1] is None:
        return None
    return (planes[0].height(pc1) < height) & (planes[1].height(pc2) < height)
