"""Per-pair refinement of the predicted flow (`egoflow test --refine-flow STEPS`, `egoflow predict`).

After the network (and `--adapt` and `--refine-pose`, where given), the flow of every point of pc1 is
optimised directly on the pair alone, starting from the prediction: Adam steps on

    mean_i ‖p_i + f_i − q(i)‖  +  λ · mean_(i,j) ‖f_i − f_j‖

where q(i) is pc2's point nearest to p_i + f_i (found again every step with a k-d tree, not a dense distance
matrix) and (i, j) runs over each point's ``neighbours`` nearest pc1 points. The first term pulls each moved
point onto pc2's surface; the second keeps neighbouring points moving together, so that a point whose
counterpart is hidden moves with its object. It follows SCOOP's test-time flow refinement (Lang et al., CVPR
2023: a per-point refinement under a Chamfer term and a neighbour smoothness term), with a one-directional
data term (pc1 → pc2), started from the decomposed model's flow. It takes the two clouds and the flow, never
the ground truth. The pose is not changed: the refined flow less the pose's rigid flow is the new residual.
Every setting was chosen on synthetic pairs (docs/guide/evaluation.md, "Inference options").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import small_gicp
import torch
from torch import Tensor

from egoflow.nsfp import NearestNeighbours

DEFAULT_LR = 0.1          # metres: Adam's step size on the flow
DEFAULT_SMOOTHNESS = 5.0  # λ
DEFAULT_NEIGHBOURS = 8


@dataclass(frozen=True)
class FlowRefinementSettings:
    steps: int                              # Adam steps
    lr: float = DEFAULT_LR
    smoothness: float = DEFAULT_SMOOTHNESS
    neighbours: int = DEFAULT_NEIGHBOURS    # pc1 neighbours per point in the smoothness term

    def __post_init__(self):
        if self.steps < 1:
            raise ValueError(f"steps must be at least 1, not {self.steps}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, not {self.lr}")
        if not self.smoothness >= 0:
            raise ValueError(f"smoothness must be ≥ 0, not {self.smoothness}")
        if self.neighbours < 1:
            raise ValueError(f"neighbours must be at least 1, not {self.neighbours}")

    def as_dict(self) -> dict:
        return {"steps": self.steps, "lr": self.lr, "smoothness": self.smoothness, "neighbours": self.neighbours,
                "loss": "mean ||p + f - nearest pc2 point|| + smoothness * mean ||f_i - f_j|| over pc1 neighbours"}


def neighbour_pairs(points: np.ndarray, neighbours: int) -> np.ndarray:
    """(E, 2) int64 (i, j): each point with its ``neighbours`` nearest other points (fewer in a small cloud)."""
    k = min(neighbours, len(points) - 1)
    if k < 1:
        return np.zeros((0, 2), dtype=np.int64)
    near, _ = small_gicp.KdTree(points, 1).batch_knn_search(points, k + 1, 1)
    near = np.asarray(near, dtype=np.int64)
    # The query point is its own nearest neighbour, except among duplicates: drop it wherever it appears.
    own = near == np.arange(len(points))[:, None]
    own[:, -1] |= ~own.any(axis=1)
    near = near[~own].reshape(len(points), k)
    return np.stack([np.repeat(np.arange(len(points)), k), near.reshape(-1)], axis=1)


def refinement_loss(ends: Tensor, targets: Tensor, flow: Tensor, pairs: Tensor, smoothness: float) -> Tensor:
    """The module docstring's loss for moved points ``ends`` (N, 3), their nearest pc2 points ``targets``."""
    data = torch.linalg.vector_norm(ends - targets, dim=-1).mean()
    if len(pairs) == 0 or smoothness == 0:
        return data
    return data + smoothness * torch.linalg.vector_norm(flow[pairs[:, 0]] - flow[pairs[:, 1]], dim=-1).mean()


def refine_flow(pc1: np.ndarray, pc2: np.ndarray, flow: np.ndarray, settings: FlowRefinementSettings) -> np.ndarray:
    """(N, 3) float64: ``flow`` of pc1 (N, 3) after ``settings.steps`` Adam steps towards pc2 (M, 3)."""
    pc1, pc2 = np.asarray(pc1, dtype=np.float64), np.asarray(pc2, dtype=np.float64)
    targets = torch.from_numpy(pc2)
    nearest_target = NearestNeighbours(targets)
    pairs = torch.from_numpy(neighbour_pairs(pc1, settings.neighbours))
    points = torch.from_numpy(pc1)
    refined = torch.tensor(np.asarray(flow, dtype=np.float64), requires_grad=True)
    optimizer = torch.optim.Adam([refined], lr=settings.lr)
    with torch.enable_grad():
        for _ in range(settings.steps):
            ends = points + refined
            loss = refinement_loss(ends, targets[nearest_target(ends)], refined, pairs, settings.smoothness)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
    return refined.detach().numpy()


def flow_refined_predictor(predictor: Callable, settings: FlowRefinementSettings) -> Callable:
    """Wraps a harness predictor (pc1 (1, N, 3), pc2 (1, M, 3)) -> (flow, pose or None, ...): the same outputs
    with the refined flow; the pose and any per-step table are the predictor's."""
    def predict(pc1: Tensor, pc2: Tensor):
        flow, *rest = predictor(pc1, pc2)
        new_flow = refine_flow(pc1[0].detach().cpu().double().numpy(), pc2[0].detach().cpu().double().numpy(),
                               flow[0].detach().cpu().double().numpy(), settings)
        return (torch.from_numpy(new_flow).to(flow)[None], *rest)
    return predict
