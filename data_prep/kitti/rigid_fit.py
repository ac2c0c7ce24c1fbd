"""Rigid motion between index-aligned point sets: weighted Kabsch, RANSAC start, robust refit.

KITTI Scene Flow 2015 has no pose ground truth; the ego-motion of a scene is the rigid motion of
its static background (docs/DATA_SPEC.md §C5). Convention (docs/DESIGN.md): q ≈ R p + t.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_THRESHOLD_M = 0.05     # inlier residual floor: well above the ~6 mm quantisation at 35 m
MAD_FACTOR = 3.0           # threshold = max(MIN_THRESHOLD_M, median + MAD_FACTOR · 1.4826 · MAD)
RANSAC_HYPOTHESES = 128
FIT_POINTS = 20000         # the refinement runs on a random subset of at most this many pairs
SCORE_POINTS = 1000        # RANSAC hypotheses are scored on the first this many of that subset
MAX_ITERATIONS = 10


def kabsch(p: np.ndarray, q: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) minimising Σ wᵢ‖R pᵢ + t − qᵢ‖² for (N, 3) p, q; also batched over leading axes."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    w = np.ones(p.shape[:-1]) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum(axis=-1, keepdims=True)
    mu_p = np.einsum("...n,...ni->...i", w, p)
    mu_q = np.einsum("...n,...ni->...i", w, q)
    weighted = (p - mu_p[..., None, :]) * w[..., None]
    cov = np.swapaxes(weighted, -1, -2) @ (q - mu_q[..., None, :])
    u, _, vt = np.linalg.svd(cov)
    # Flip the last singular direction when needed so that R is a rotation, not a reflection.
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    vt = vt * np.stack([np.ones_like(d), np.ones_like(d), d], axis=-1)[..., :, None]
    rotation = np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)
    translation = mu_q - np.einsum("...ij,...j->...i", rotation, mu_p)
    return rotation, translation


def residuals(p: np.ndarray, q: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """‖R p + t − q‖ per pair, in the dtype of p (float32 input stays float32: half the memory traffic).

    Written per coordinate rather than as ``p @ R.T``: a BLAS call with an inner size of 3 gains
    nothing, and OpenBLAS's spinning threads then slow every following numpy operation on a busy
    machine (measured: 8x on 2 shared cores).
    """
    r = rotation.astype(p.dtype)
    t = translation.astype(p.dtype)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    total = np.zeros(len(p), dtype=p.dtype)
    for i in range(3):  # three coordinates, not points
        d = r[i, 0] * x + r[i, 1] * y + r[i, 2] * z + t[i] - q[:, i]
        total += d * d
    return np.sqrt(total)


def as_pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = translation
    return pose


@dataclass
class RigidFit:
    pose: np.ndarray          # (4, 4) float64, q ≈ R p + t
    inliers: np.ndarray       # (N,) bool over all given pairs
    threshold_m: float        # final inlier residual threshold
    rms_m: float              # RMS residual of the inliers
    iterations: int

    @property
    def inlier_fraction(self) -> float:
        return float(self.inliers.mean()) if self.inliers.size else 0.0


def _threshold(res: np.ndarray, min_threshold: float) -> float:
    median = np.median(res)
    mad = np.median(np.abs(res - median))
    return max(min_threshold, float(median + MAD_FACTOR * 1.4826 * mad))


def robust_rigid_fit(
    p: np.ndarray, q: np.ndarray, *,
    min_threshold: float = MIN_THRESHOLD_M, seed: int = 0, fit_points: int = FIT_POINTS,
) -> RigidFit:
    """Rigid motion of the majority of the pairs, ignoring the rest (moving objects, bad depth).

    1. RANSAC on 3-pair samples picks the hypothesis with most residuals < min_threshold.
    2. Trimmed least squares: refit on the inliers; the threshold becomes
       max(min_threshold, median + 3·1.4826·MAD) of the inliers' residuals; repeat until the
       inlier set no longer changes.
    Both steps use a random subset of at most `fit_points` pairs (RANSAC scores hypotheses on
    SCORE_POINTS of them); the inliers and the RMS are then computed over every pair.
    """
    p, q = np.asarray(p), np.asarray(q)
    if len(p) < 3:
        raise ValueError(f"a rigid fit needs at least 3 point pairs, got {len(p)}")
    rng = np.random.default_rng(seed)
    # Drawn with replacement: O(size) instead of O(N), and a repeated pair changes nothing.
    subset = rng.integers(0, len(p), size=fit_points) if len(p) > fit_points else rng.permutation(len(p))
    ps, qs = p[subset].astype(np.float64), q[subset].astype(np.float64)

    samples = rng.integers(0, len(ps), size=(RANSAC_HYPOTHESES, 3))
    rotations, translations = kabsch(ps[samples], qs[samples])
    pv, qv = ps[:SCORE_POINTS], qs[:SCORE_POINTS]  # the subset is already in random order
    squared = np.zeros((RANSAC_HYPOTHESES, len(pv)))
    for i in range(3):  # per coordinate, (hypotheses, points) at a time
        d = (rotations[:, i, 0, None] * pv[:, 0] + rotations[:, i, 1, None] * pv[:, 1]
             + rotations[:, i, 2, None] * pv[:, 2] + translations[:, i, None] - qv[:, i])
        squared += d * d
    support = (squared < min_threshold**2).sum(axis=1)
    best = int(np.argmax(support))
    inliers = residuals(ps, qs, rotations[best], translations[best]) < min_threshold
    threshold = min_threshold

    rotation, translation = rotations[best], translations[best]
    iterations = 0
    while iterations < MAX_ITERATIONS and inliers.sum() >= 3:
        iterations += 1
        rotation, translation = kabsch(ps[inliers], qs[inliers])
        res = residuals(ps, qs, rotation, translation)
        threshold = _threshold(res[inliers], min_threshold)
        updated = res < threshold
        if np.array_equal(updated, inliers):
            break
        inliers = updated
    if inliers.sum() < 3:
        return RigidFit(np.eye(4), np.zeros(len(p), dtype=bool), threshold, float("nan"), iterations)

    # The subset fixes the motion (thousands of pairs: sub-mm precision); one pass over every
    # pair gives the inliers and their RMS.
    res = residuals(p, q, rotation, translation)
    all_inliers = res < threshold
    rms = float(np.sqrt(np.mean(np.square(res[all_inliers], dtype=np.float64)))) if all_inliers.any() else float("nan")
    return RigidFit(as_pose(rotation, translation), all_inliers, threshold, rms, iterations)
