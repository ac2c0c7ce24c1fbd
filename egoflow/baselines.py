"""Non-learned baselines evaluated in the same harness as the networks: zero flow and rigid ICP."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import small_gicp
import torch
from torch import Tensor


@dataclass(frozen=True)
class ICPConfig:
    """The ICP baseline's settings. The defaults had the lowest EPE3D of a 36-setting sweep on 100 synthetic
    FlyingThings3D-like pairs at 8192 points (`scripts/test_time_sweep.py icp`, docs/guide/evaluation.md):
    coarser voxels than the points' spacing keep ICP out of the local minima of dense, partly moving clouds."""

    max_correspondence_distance: float = 1.0   # m
    max_iterations: int = 100
    downsampling_resolution: float = 0.2       # voxel grid (m) before matching; small_gicp needs one > 0
    num_threads: int = 1

    def __post_init__(self) -> None:
        if not (self.max_correspondence_distance > 0 and self.downsampling_resolution > 0
                and self.max_iterations >= 1 and self.num_threads >= 1):
            raise ValueError(f"{self}: expected distances > 0 and at least one iteration and thread")


@dataclass
class BaselineOutput:
    flow: Tensor          # (B, N, 3)
    pose: Tensor | None   # (B, 4, 4) or None


def zero_flow(pc1: Tensor, pc2: Tensor) -> BaselineOutput:
    """Predicts no motion: the floor every method must beat."""
    return BaselineOutput(flow=torch.zeros_like(pc1), pose=torch.eye(4).expand(pc1.shape[0], 4, 4).clone())


def icp_pose(source: np.ndarray, target: np.ndarray, cfg: ICPConfig = ICPConfig(),
             init: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) float64 rigid motion T with target ≈ T·source, point-to-point ICP (small_gicp) from ``init``
    (identity by default); source (N, 3), target (M, 3)."""
    result = small_gicp.align(
        np.ascontiguousarray(target, dtype=np.float64), np.ascontiguousarray(source, dtype=np.float64),
        init_T_target_source=np.eye(4) if init is None else np.asarray(init, dtype=np.float64),
        registration_type="ICP", downsampling_resolution=cfg.downsampling_resolution,
        max_correspondence_distance=cfg.max_correspondence_distance,
        max_iterations=cfg.max_iterations, num_threads=cfg.num_threads)
    return np.asarray(result.T_target_source)


def icp_flow(pc1: Tensor, pc2: Tensor, cfg: ICPConfig = ICPConfig()) -> BaselineOutput:
    """Point-to-point ICP (small_gicp) of pc1 onto pc2 per sample; the flow is the rigid motion of pc1."""
    poses = [icp_pose(a, b, cfg) for a, b in zip(pc1.detach().cpu().double().numpy(),
                                                  pc2.detach().cpu().double().numpy())]
    pose = torch.from_numpy(np.stack(poses)).to(pc1.dtype)
    moved = pc1 @ pose[:, :3, :3].transpose(1, 2).to(pc1.device) + pose[:, None, :3, 3].to(pc1.device)
    return BaselineOutput(flow=moved - pc1, pose=pose.to(pc1.device))
