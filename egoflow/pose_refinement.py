"""ICP-refined ego-motion (`egoflow test --refine-pose icp`, `egoflow predict --refine-pose icp`).

The network's pose is ICP's initial guess (the network gives ICP its basin, ICP is precise where it
converges), on the points the model judges static: the fraction ``static_fraction`` of pc1's points with the
smallest predicted non-rigid flow ‖d_nr‖. Those points take the refined rigid flow (R'−I)·p + t'. The
others keep a residual flow: ``residual="keep"``, the model's total flow unchanged; ``"recompute"``, the
refined rigid flow plus the model's non-rigid flow.

``static_rule="nearer"`` (an option) also judges static, after ICP, every other point that the refined rigid
flow carries nearer to pc2 (its nearest pc2 point) than the flow it would otherwise take: a static point lands
on pc2's surface under the ego-motion, a moving one does not.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import small_gicp
import torch
from torch import Tensor

from egoflow.base.errors import EgoflowError
from egoflow.baselines import ICPConfig, icp_pose

class PoseRefinementError(EgoflowError, ValueError):
    """A model without a pose branch: there is no ego-motion to refine."""


RESIDUAL_MODES = ("keep", "recompute")
STATIC_RULES = ("residual", "nearer")  # residual: the ICP set only; nearer: also where the rigid flow lands nearer
# ICP from the network's pose starts near the answer: a closer correspondence cut than the baseline's. This,
# the static share and the residual rule were chosen on synthetic pairs (docs/guide/evaluation.md).
REFINEMENT_ICP = ICPConfig(max_correspondence_distance=0.2, max_iterations=30, downsampling_resolution=0.05)


@dataclass(frozen=True)
class PoseRefinementSettings:
    static_fraction: float = 0.3     # share of pc1's points judged static (smallest ‖non-rigid flow‖)
    residual: str = "keep"           # the other points' flow: keep | recompute (module docstring)
    static_rule: str = "residual"    # residual | nearer (module docstring)
    icp: ICPConfig = field(default_factory=lambda: REFINEMENT_ICP)

    def __post_init__(self):
        if not 0.0 < self.static_fraction <= 1.0:
            raise ValueError(f"static_fraction must lie in (0, 1], not {self.static_fraction}")
        if self.residual not in RESIDUAL_MODES:
            raise ValueError(f"residual must be one of {', '.join(RESIDUAL_MODES)}, not {self.residual!r}")
        if self.static_rule not in STATIC_RULES:
            raise ValueError(f"static_rule must be one of {', '.join(STATIC_RULES)}, not {self.static_rule!r}")

    def as_dict(self) -> dict:
        rule = "smallest ||non-rigid flow||"
        if self.static_rule == "nearer":
            rule += ", then every point the refined rigid flow carries nearer pc2"
        return {"method": "icp", "static_rule": rule,
                "static_fraction": self.static_fraction, "residual": self.residual,
                "icp": {"type": "point-to-point (small_gicp)", **vars(self.icp)}}


def static_points(nonrigid: np.ndarray, fraction: float) -> np.ndarray:
    """(N,) bool: the ceil(fraction·N) points (at least 3) with the smallest ‖non-rigid flow‖; ties by index."""
    speed = np.linalg.norm(nonrigid, axis=1)
    count = min(len(speed), max(3, int(np.ceil(fraction * len(speed)))))
    mask = np.zeros(len(speed), dtype=bool)
    mask[np.argsort(speed, kind="stable")[:count]] = True
    return mask


def lands_nearer(pc2: np.ndarray, ends: np.ndarray, other_ends: np.ndarray) -> np.ndarray:
    """(N,) bool: whether ``ends[i]`` lies at most as near its nearest pc2 point as ``other_ends[i]`` does."""
    tree = small_gicp.KdTree(pc2, 1)
    _, near = tree.batch_nearest_neighbor_search(ends, 1)
    _, other = tree.batch_nearest_neighbor_search(other_ends, 1)
    return np.asarray(near) <= np.asarray(other)


def rigid_flow(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(R − I)·p + t for every row of ``points``."""
    return points @ (pose[:3, :3] - np.eye(3)).T + pose[:3, 3]


def refine_pose_icp(pc1: np.ndarray, pc2: np.ndarray, flow: np.ndarray, nonrigid: np.ndarray, pose: np.ndarray,
                    settings: PoseRefinementSettings = PoseRefinementSettings()
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(flow (N, 3), pose (4, 4), static (N,) bool) after ICP from ``pose`` on pc1's static points onto pc2.

    ``flow``, ``nonrigid``: the model's total and non-rigid flow of pc1 (N, 3); pc2 (M, 3)."""
    pc1, pc2 = np.asarray(pc1, dtype=np.float64), np.asarray(pc2, dtype=np.float64)
    static = static_points(np.asarray(nonrigid, dtype=np.float64), settings.static_fraction)
    refined = icp_pose(pc1[static], pc2, settings.icp, init=np.asarray(pose, dtype=np.float64))
    ego = rigid_flow(pc1, refined)
    others = np.asarray(flow, dtype=np.float64) if settings.residual == "keep" else ego + nonrigid
    if settings.static_rule == "nearer":
        static = static | lands_nearer(pc2, pc1 + ego, pc1 + others)
    return np.where(static[:, None], ego, others), refined, static


def refined_predictor(predictor: Callable, settings: PoseRefinementSettings) -> Callable:
    """Wraps a harness predictor (pc1 (1, N, 3), pc2 (1, M, 3)) -> (flow, pose, ...) of a decomposed model: the
    same outputs with the ICP-refined flow and pose. The non-rigid flow is the flow less the pose's rigid
    flow. The per-step table (any third output) stays the network's own refinement steps."""
    def predict(pc1: Tensor, pc2: Tensor):
        flow, pose, *rest = predictor(pc1, pc2)
        points = pc1[0].detach().cpu().double().numpy()
        total = flow[0].detach().cpu().double().numpy()
        first_pose = pose[0].detach().cpu().double().numpy()
        new_flow, new_pose, _ = refine_pose_icp(points, pc2[0].detach().cpu().double().numpy(), total,
                                                total - rigid_flow(points, first_pose), first_pose, settings)
        return (torch.from_numpy(new_flow).to(flow)[None], torch.from_numpy(new_pose).to(pose)[None], *rest)
    return predict
