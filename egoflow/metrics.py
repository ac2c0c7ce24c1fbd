"""Evaluation metrics of the scene-flow protocol shared by every published method (docs/DESIGN.md "Metrics").

Per pair each metric is a mean over points; a data set's figure is the mean over pairs
(:class:`MetricAccumulator`). Inputs are torch tensors, channels-last. The names and table headers
of the metrics are :data:`egoflow.metric_labels.METRIC_LABELS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import roma
import torch
from torch import Tensor

from egoflow.data_prep.camera import CV_TO_HPL
from egoflow.base.errors import EgoflowError

# Thresholds of the protocol (metres, pixels and fractions).
STRICT_EPE, STRICT_REL = 0.05, 0.05
RELAX_EPE, RELAX_REL = 0.1, 0.1
OUTLIER_EPE, OUTLIER_REL = 0.3, 0.1
ACC2D_PX, ACC2D_REL = 3.0, 0.05
GT_NORM_EPS_3D, GT_NORM_EPS_2D = 1e-4, 1e-5
# A point is static when its true flow is the true pose's rigid flow to within this (metres).
STATIC_TOLERANCE = 0.05
MOTION_CLASSES = ("static", "dynamic")


def point_errors_3d(pred: Tensor, gt: Tensor) -> tuple[Tensor, Tensor]:
    """Per-point end-point error and relative error ``error / (‖gt‖ + 1e-4)`` of flows (N, 3)."""
    error = torch.linalg.vector_norm(gt - pred, dim=-1)
    return error, error / (torch.linalg.vector_norm(gt, dim=-1) + GT_NORM_EPS_3D)


def accurate_relax(pred: Tensor, gt: Tensor) -> Tensor:
    """(N,) bool: the points that count for Acc3D relax."""
    error, relative = point_errors_3d(pred, gt)
    return (error < RELAX_EPE) | (relative < RELAX_REL)


def scene_flow_3d(pred: Tensor, gt: Tensor) -> dict[str, Tensor]:
    """EPE3D, Acc3D strict / relax and Outliers3D of one pair: ``pred``, ``gt`` (N, 3)."""
    error, relative = point_errors_3d(pred, gt)
    return {
        "EPE3D": error.mean(),
        "Acc3D_strict": ((error < STRICT_EPE) | (relative < STRICT_REL)).double().mean(),
        "Acc3D_relax": accurate_relax(pred, gt).double().mean(),
        "Outliers3D": ((error > OUTLIER_EPE) | (relative > OUTLIER_REL)).double().mean(),
    }


def static_points(pc1: Tensor, flow_gt: Tensor, pose_gt: Tensor) -> Tensor:
    """(N,) bool: the points of ``pc1`` (N, 3) whose true flow is the rigid flow (R - I)·p + t of the true
    pose ``pose_gt`` (4, 4) to within :data:`STATIC_TOLERANCE`; the others are dynamic."""
    pose = pose_gt.to(pc1.dtype)
    rigid = pc1 @ (pose[:3, :3] - torch.eye(3, dtype=pc1.dtype, device=pc1.device)).T + pose[:3, 3]
    return torch.linalg.vector_norm(flow_gt - rigid, dim=-1) < STATIC_TOLERANCE


def motion_class_metrics(pc1: Tensor, pred: Tensor, gt: Tensor, pose_gt: Tensor) -> dict[str, float]:
    """EPE3D and Acc3D relax over the static points of one pair, and over its dynamic points, each a mean
    over that class's points (``EPE3D_static``, ``Acc3D_relax_static``, ``EPE3D_dynamic``, ...), as
    floats; a class without points in this pair is left out."""
    static = static_points(pc1, gt, pose_gt)
    out = {}
    for name, members in zip(MOTION_CLASSES, (static, ~static)):
        if bool(members.any()):
            error = torch.linalg.vector_norm(gt[members] - pred[members], dim=-1)
            out[f"EPE3D_{name}"] = error.mean()
            out[f"Acc3D_relax_{name}"] = accurate_relax(pred[members], gt[members]).double().mean()
    return {k: float(v) for k, v in out.items()}


def with_class_means(means: dict[str, float]) -> dict[str, float]:
    """``means`` (a data set's figures) with the mean of the static and the dynamic figure of EPE3D and of
    Acc3D relax (``EPE3D_mean_sd``, ``Acc3D_relax_mean_sd``), where the data set has both classes."""
    out = dict(means)
    for metric in ("EPE3D", "Acc3D_relax"):
        parts = [means.get(f"{metric}_{name}") for name in MOTION_CLASSES]
        if all(part is not None for part in parts):
            out[f"{metric}_mean_sd"] = sum(parts) / len(parts)
    return out


def project(points: Tensor, proj: Tensor) -> Tensor:
    """Pixel coordinates (N, 2) of HPL-frame ``points`` (N, 3) under ``proj`` (3, 4) acting on OpenCV coordinates."""
    flip = points.new_tensor(CV_TO_HPL)  # its own inverse: HPL -> the OpenCV axes P acts on
    proj = proj.to(points.dtype)
    uvw = (points * flip) @ proj[:, :3].T + proj[:, 3]
    return uvw[:, :2] / uvw[:, 2:3]


def optical_flow(pc1: Tensor, flow: Tensor, proj: Tensor) -> Tensor:
    """Optical flow (N, 2) induced by the scene flow ``flow`` of ``pc1`` (both (N, 3))."""
    return project(pc1 + flow, proj) - project(pc1, proj)


def optical_flow_2d(pred_2d: Tensor, gt_2d: Tensor) -> dict[str, Tensor]:
    """EPE2D (px) and Acc2D of one pair's projected flows (N, 2)."""
    error = torch.linalg.vector_norm(gt_2d - pred_2d, dim=-1)
    relative = error / (torch.linalg.vector_norm(gt_2d, dim=-1) + GT_NORM_EPS_2D)
    return {"EPE2D": error.mean(), "Acc2D": ((error < ACC2D_PX) | (relative < ACC2D_REL)).double().mean()}


def rotation_error_deg(r_pred: Tensor, r_gt: Tensor) -> Tensor:
    """ROE: geodesic angle between rotations (..., 3, 3), in degrees; the arccos argument is clamped.

    The angle of :func:`egoflow.data_prep.rigid.rotation_angle_deg` (of ``r_pred.T @ r_gt``), batched on tensors."""
    return torch.rad2deg(roma.rotmat_geodesic_distance(r_pred.double(), r_gt.double()))


def translation_error(t_pred: Tensor, t_gt: Tensor) -> Tensor:
    """RLE: Euclidean distance between translations (..., 3)."""
    return torch.linalg.vector_norm(t_pred - t_gt, dim=-1)


def pair_metrics(
    pc1: Tensor,
    flow_pred: Tensor,
    flow_gt: Tensor,
    proj: Tensor | None = None,
    pose_pred: Tensor | None = None,
    pose_gt: Tensor | None = None,
) -> dict[str, float]:
    """Every metric of the protocol for one pair; 2D metrics need ``proj``, ROE / RLE need both 4x4 poses."""
    out = scene_flow_3d(flow_pred, flow_gt)
    if proj is not None:
        out |= optical_flow_2d(optical_flow(pc1, flow_pred, proj), optical_flow(pc1, flow_gt, proj))
    if pose_pred is not None and pose_gt is not None:
        out["ROE"] = rotation_error_deg(pose_pred[:3, :3], pose_gt[:3, :3])
        out["RLE"] = translation_error(pose_pred[:3, 3].double(), pose_gt[:3, 3].double())
    return {k: float(v) for k, v in out.items()}


class NonFiniteMetricError(EgoflowError, ValueError):
    """A pair's metric came out NaN or infinite (a prediction that is not finite): a mean over pairs would
    hide it, so the pair and the metric are named instead."""


@dataclass
class MetricAccumulator:
    """Mean over pairs of per-pair metrics; a metric absent for some pairs averages over the pairs that have it."""

    sums: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def add(self, metrics: dict[str, float], pair: str = "a pair") -> None:
        """``pair`` names the pair in the error (``FILE: pair ID``) when a metric is not finite."""
        bad = {key: value for key, value in metrics.items() if not math.isfinite(value)}
        if bad:
            shown = ", ".join(f"{key} ({value})" for key, value in bad.items())
            raise NonFiniteMetricError(f"{pair}: metric {shown} is not finite: the prediction holds NaN or "
                                       "infinity")
        for key, value in metrics.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
            self.counts[key] = self.counts.get(key, 0) + 1

    def means(self) -> dict[str, float]:
        return {key: self.sums[key] / self.counts[key] for key in self.sums}
