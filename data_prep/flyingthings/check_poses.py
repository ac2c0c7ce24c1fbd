"""The pose-convention self-check of docs/DATA_SPEC.md §B6, run on written pairs.

For a sample of pairs, the share of points whose ground-truth flow the ego-motion explains,
‖pc1 + flow − (R·pc1 + t)‖ < tol, is computed for the chosen convention and for each plausible wrong
one. On real data the chosen convention should explain about the static background share and every
alternative almost nothing. Every camera_data frame is also checked to be a rig with the right camera
at +baseline along the left camera's x axis and an orthonormal rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egoflow.data_prep.flyingthings.index import SubsetIndex
from egoflow.data_prep.flyingthings.plan import pose_frames
from egoflow.data_prep.flyingthings.poses import pose_alternatives, rig_errors
from egoflow.data_prep.store.reader import PairStore


@dataclass
class ConventionResult:
    name: str
    fractions: list[float]  # per checked pair

    @property
    def mean(self) -> float:
        return float(np.mean(self.fractions)) if self.fractions else float("nan")


@dataclass
class PoseCheck:
    pairs: list[str]                    # checked pair ids (sampled pairs that have a pose)
    conventions: list[ConventionResult]  # the chosen one first
    cross_scene: list[str]              # checked pairs whose pose spans two scenes (paper pairing)
    max_rig_offset_error: float         # max |inv(L)·R − translation(baseline, 0, 0)| over all frames
    max_orthonormal_error: float        # max |RᵀR − I| over all frames


def explained_fraction(pc1: np.ndarray, flow: np.ndarray, pose: np.ndarray, tol: float) -> float:
    """Share of points with ‖pc1 + flow − (R·pc1 + t)‖ < tol."""
    p1 = pc1.astype(np.float64)
    residual = p1 + flow - (p1 @ pose[:3, :3].T + pose[:3, 3])
    return float(np.mean(np.einsum("ij,ij->i", residual, residual) < tol * tol))


def check_poses(
    store_path, index: SubsetIndex, pairing: str, *, pairs: int, seed: int = 0, tol: float = 0.01,
    baseline: float = 1.0,
) -> PoseCheck:
    """Check `pairs` random pairs of a written file (fewer if it holds fewer)."""
    with PairStore(store_path) as store:
        rng = np.random.default_rng(seed)
        ids = sorted(rng.choice(store.ids, size=min(pairs, len(store.ids)), replace=False).tolist())
        results: dict[str, ConventionResult] = {}
        checked, cross = [], []
        for pair_id in ids:
            record = store[pair_id]
            first, second = pose_frames(index, int(pair_id), pairing)
            cam1, cam2 = index.camera(first), index.camera(second) if second else None
            if cam1 is None or cam2 is None:
                continue  # written without a pose (--no-require-pose)
            checked.append(pair_id)
            if first.scene != second.scene:
                cross.append(pair_id)
            for name, pose in pose_alternatives(cam1.left, cam2.left).items():
                results.setdefault(name, ConventionResult(name, [])).fractions.append(
                    explained_fraction(record.pc1, record.flow, pose, tol))
    frames = [c for scene in index.scenes.values() if scene.cameras for c in scene.cameras.values()]
    offset, orthonormal = rig_errors(np.stack([c.left for c in frames]), np.stack([c.right for c in frames]),
                                     baseline)
    return PoseCheck(checked, list(results.values()), cross, float(offset.max()), float(orthonormal.max()))
