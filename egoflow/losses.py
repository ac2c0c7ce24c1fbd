"""The paper's loss terms (§3.2) and their weighting per training mode (docs/DESIGN.md "Training modes").

Every term is a mean over points per sample, then a mean over the batch. Clouds are (B, N, 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import torch
from torch import Tensor

from egoflow import geometry


@dataclass(frozen=True)
class LossWeights:
    epe3d: float = 1.0
    nonrigid: float = 1.0
    rigid: float = 1.0
    forward_backward: float = 0.0
    nearest_neighbour: float = 0.0
    rotation: float = 10.0  # w_rot inside the rigid loss

    @property
    def supervised(self) -> bool:
        return self.epe3d > 0 or self.nonrigid > 0 or self.rigid > 0

    @property
    def self_supervised(self) -> bool:
        return self.forward_backward > 0 or self.nearest_neighbour > 0


MODE_WEIGHTS = {
    "full": LossWeights(1, 1, 1, 0, 0),
    "hybrid": LossWeights(1, 1, 1, 1, 1),
    "self": LossWeights(0, 0, 0, 1, 1),
}


def end_point_error(pred: Tensor, gt: Tensor) -> Tensor:
    """Mean Euclidean distance between flows (B, N, 3): L_epe3d and, on non-rigid flows, L_nr."""
    return torch.linalg.vector_norm(pred - gt, dim=-1).mean()


def rigid_loss(euler_pred: Tensor, t_pred: Tensor, euler_gt: Tensor, t_gt: Tensor, w_rot: float) -> Tensor:
    """L_r = w_rot · mean ‖r − r̂‖ + mean ‖t − t̂‖ over the batch (Euler angles sxyz, radians)."""
    rot = torch.linalg.vector_norm(euler_pred - euler_gt, dim=-1).mean()
    trans = torch.linalg.vector_norm(t_pred - t_gt, dim=-1).mean()
    return w_rot * rot + trans


def nearest_neighbours(query: Tensor, cloud: Tensor, chunk: int = 4096) -> Tensor:
    """For each query point (B, N, 3) the nearest point of ``cloud`` (B, M, 3); chunked to bound memory."""
    nearest = []
    for start in range(0, query.shape[1], chunk):
        q = query[:, start:start + chunk]
        index = torch.cdist(q.detach(), cloud.detach()).argmin(dim=-1)  # (B, n)
        nearest.append(torch.gather(cloud, 1, index.unsqueeze(-1).expand(-1, -1, 3)))
    return torch.cat(nearest, dim=1)


def nearest_neighbour_loss(warped: Tensor, nearest: Tensor) -> Tensor:
    """L_nn: mean distance of the forward-warped points x̃2 = x1 + d̂ to their nearest neighbours in pc2."""
    return torch.linalg.vector_norm(warped - nearest, dim=-1).mean()


def anchor_points(warped: Tensor, nearest: Tensor) -> Tensor:
    """x2* = (x̃2 + x_nn) / 2 (Mittal et al. 2020): the start of the backward half of the cycle."""
    return 0.5 * (warped + nearest)


def cycle_loss(pc1: Tensor, anchor: Tensor, backward_flow: Tensor) -> Tensor:
    """L_fb: mean distance between x1 and x̃1 = x2* + d̂_backward at the end of the forward-backward cycle."""
    return torch.linalg.vector_norm(pc1 - (anchor + backward_flow), dim=-1).mean()


def self_supervised_terms(pc1: Tensor, pc2: Tensor, flow: Tensor,
                          backward_flow: Callable[[Tensor], Tensor]) -> dict[str, Tensor]:
    """L_nn and L_fb of the forward flow ``flow`` of pc1 towards pc2; ``backward_flow(anchor)`` predicts the
    flow from the anchor points x2* back to pc1 (the cycle's second pass). Nothing but the two clouds and
    the model's own predictions enters: no ground truth."""
    warped = pc1 + flow
    nearest = nearest_neighbours(warped, pc2)
    anchor = anchor_points(warped, nearest)
    return {"nearest_neighbour": nearest_neighbour_loss(warped, nearest),
            "forward_backward": cycle_loss(pc1, anchor, backward_flow(anchor))}


def refinement_step_weights(k: int, kind: str, gamma: float) -> list[float]:
    """Weights of the K partial products in the every-step rigid loss, summing to 1 so the term keeps the
    scale of the final-pose loss: ``uniform`` 1/K each, ``increasing`` ∝ γ^(K−i) for step i = 1..K."""
    if kind == "uniform":
        raw = [1.0] * k
    elif kind == "increasing":
        raw = [gamma ** (k - i) for i in range(1, k + 1)]
    else:
        raise ValueError(f"step weights must be uniform or increasing, not {kind!r}")
    total = sum(raw)
    return [w / total for w in raw]


def partial_products(steps: Sequence[Tensor]) -> list[Tensor]:
    """ΔT_1, ΔT_2·ΔT_1, …, ΔT_K⋯ΔT_1 (each (B, 4, 4)): the pose after every refinement step."""
    out, pose = [], None
    for step in steps:
        pose = step if pose is None else geometry.compose(step, pose)
        out.append(pose)
    return out


def every_step_rigid_loss(steps: Sequence[Tensor], euler_gt: Tensor, t_gt: Tensor, w_rot: float,
                          weights: Sequence[float]) -> Tensor:
    """Σ_i w_i · L_r(ΔT_i⋯ΔT_1, T_gt): every step must bring the cloud closer, not only the last."""
    terms = [w * rigid_loss(geometry.matrix_to_euler(geometry.rotation_of(p)), geometry.translation_of(p),
                            euler_gt, t_gt, w_rot)
             for w, p in zip(weights, partial_products(steps))]
    return sum(terms)
