"""The Python API: a trained model that predicts scene flow for any two clouds, in the clouds' own frame.

    from egoflow import load_model
    model = load_model("runs/hybrid/checkpoints/last.ckpt")      # or "pretrained:NAME"
    out = model.predict(pc1, pc2, iters=5, frame="lidar")        # numpy or torch, (N, 3) or (N, >=3)
    out.flow, out.ego_flow, out.nonrigid_flow, out.pose          # in the frame of the input

The network works in the HPL frame (x left, y up, z forward). An input frame is a rotation A
with p_hpl = A·p: ``opencv`` (x right, y down, z forward) flips x and y, ``lidar`` (x forward,
y left, z up; KITTI Velodyne) permutes the axes. Flows come back as Aᵀ·f and the pose as Aᵀ·T·A.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional, Union

import numpy as np
import torch

from egoflow.base.errors import EgoflowError
from egoflow.base.schema import MAX_SEED
from egoflow.data_prep.camera import CV_TO_HPL, flip_matrix
from egoflow.data_prep.io.point_files import transposed_problem
from egoflow.data_prep.coordinates import coordinate_problems
from egoflow.models.config import MAX_ITERS

if TYPE_CHECKING:
    from egoflow.flow_refinement import FlowRefinementSettings
    from egoflow.pose_refinement import PoseRefinementSettings
    from egoflow.test_time import AdaptationSettings

# p_hpl = A @ p_frame; each A is a rotation (det +1), so Aᵀ maps back.
HPL_FROM = {
    "hpl": np.eye(3),
    "opencv": flip_matrix(CV_TO_HPL),
    "lidar": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}
FRAMES = tuple(HPL_FROM)
# The network runs on any number of points, but no rigid motion is determined by fewer than three.
MIN_POINTS = 3

Cloud = Union[np.ndarray, torch.Tensor]


class PredictionInputError(EgoflowError, ValueError):
    """A cloud the model cannot take (shape, non-finite values, too few points, unknown frame)."""


@dataclass
class FlowPrediction:
    """One pair's prediction, in the input's frame; rows follow ``indices`` of pc1 (all rows by default)."""

    flow: np.ndarray            # (N, 3) float32: pc1[indices] + flow ≈ where the points are in pc2
    ego_flow: np.ndarray        # (N, 3) the camera's motion at those points: (R - I)·p + t
    nonrigid_flow: np.ndarray   # (N, 3) flow - ego_flow
    pose: np.ndarray            # (4, 4) float64 T with p2 = R·p1 + t for static points (identity for "total")
    iters: int                  # pose refinement steps K that were run
    frame: str
    indices: np.ndarray         # (N,) int64 rows of the input pc1
    decomposed: bool            # False: a total-flow model (no pose; ego_flow is zero)


def load_model(checkpoint: Union[str, os.PathLike], *, device: str = "cpu", trust: bool = False,
               precision: str = "32-true") -> EgoFlowModel:
    """A model ready to predict from a checkpoint path or ``pretrained:NAME`` (a model shipped in the
    package, resolved by :func:`egoflow.checkpoint_io.load_checkpoint`); ``trust=True`` allows checkpoints
    that need arbitrary unpickling. A ``device`` this machine does not have is a one-line DeviceError, a
    ``precision`` (egoflow.precision.INFERENCE_PRECISIONS) it cannot run a PrecisionError, and a
    ``checkpoint`` that is no path (None) or no file (a folder) a one-line CheckpointError."""
    from egoflow.devices import check_device
    from egoflow.evaluation.loading import load_network
    from egoflow.precision import check_precision
    from egoflow.data.config import evaluation_max_depth

    check_device(device)
    check_precision(precision, torch.device(device).type)
    loaded = load_network(checkpoint, map_location=device, trust=trust)
    return EgoFlowModel(loaded.network, loaded.iters_eval, device, source=str(checkpoint), precision=precision,
                        max_depth=evaluation_max_depth(loaded.stored))


def as_points(cloud: Cloud, name: str) -> np.ndarray:
    """(N, 3) float32 from an (N, 3) or (N, >=3) numpy array or tensor (x, y, z first), checked."""
    if isinstance(cloud, torch.Tensor):
        cloud = cloud.detach().cpu().numpy()
    array = np.asarray(cloud)
    if array.dtype.kind not in "iuf" or array.ndim != 2 or array.shape[1] < 3:
        raise PredictionInputError(f"{name}: shape {array.shape} ({array.dtype}), expected (N, 3) or (N, >=3) numbers")
    transposed = transposed_problem(array.shape)
    if transposed:
        raise PredictionInputError(f"{name}: {transposed}")
    points = np.ascontiguousarray(array[:, :3], dtype=np.float32)
    if len(points) < MIN_POINTS:
        raise PredictionInputError(f"{name}: {len(points)} point(s); the model needs at least {MIN_POINTS}")
    bad = int(np.count_nonzero(~np.isfinite(points).all(axis=1)))
    if bad:
        raise PredictionInputError(f"{name}: {bad} point(s) with non-finite coordinates")
    far = coordinate_problems(name, points)  # the same bound as a stored pair's
    if far:
        raise PredictionInputError(far[0])
    return points


def _whole_number(value: object, name: str, low: int, high: int | None = None) -> int:
    """An integer argument within [low, high]; a float, string or bool is refused, not truncated."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise PredictionInputError(f"{name}={value!r}: expected a whole number")
    if value < low or (high is not None and value > high):
        bound = f"from {low} to {high}" if high is not None else f"of {low} or more"
        raise PredictionInputError(f"{name}={value}: expected a whole number {bound}")
    return int(value)


def _hpl_matrix(frame: str) -> np.ndarray:
    if frame not in HPL_FROM:
        raise PredictionInputError(f"frame {frame!r}: choose one of {', '.join(FRAMES)}")
    return HPL_FROM[frame]


def to_hpl(points: np.ndarray, frame: str) -> np.ndarray:
    """Rows in ``frame`` -> rows in the HPL frame (the same for vectors such as flows)."""
    return np.ascontiguousarray(points @ _hpl_matrix(frame).T.astype(points.dtype))


def from_hpl(vectors: np.ndarray, frame: str) -> np.ndarray:
    return np.ascontiguousarray(vectors @ _hpl_matrix(frame).astype(vectors.dtype))


def pose_from_hpl(pose: np.ndarray, frame: str) -> np.ndarray:
    """The same rigid motion expressed in ``frame``: Aᵀ·T·A."""
    a = np.eye(4)
    a[:3, :3] = _hpl_matrix(frame)
    return a.T @ pose @ a


class EgoFlowModel:
    """A loaded network with the frame conversions and the protocol's point sampling around it."""

    def __init__(self, network: torch.nn.Module, default_iters: int, device: str = "cpu", source: str = "",
                 precision: str = "32-true", *, max_depth: float):
        self.network = network.eval()
        self.precision = precision  # a -mixed one: the network runs under autocast, its outputs float32
        self.default_iters = default_iters
        self.max_depth = max_depth      # the depth cut `egoflow test` scores this model at (m)
        self.device = device
        self.source = source
        self.decomposed = getattr(network, "pose_net", None) is not None

    def predict(self, pc1: Cloud, pc2: Cloud, *, iters: Optional[int] = None, frame: str = "hpl",
                points: Union[int, str, None] = None, seed: int = 0, adapt: Optional["AdaptationSettings"] = None,
                refine_pose: Optional["PoseRefinementSettings"] = None,
                refine_flow: Optional["FlowRefinementSettings"] = None) -> FlowPrediction:
        """Scene flow of pc1's points towards pc2. ``points`` None or "all": every point of both clouds;
        N: N points of each cloud drawn independently (all of a cloud that has fewer), as
        ``egoflow test`` samples; ``seed`` fixes the draw. ``adapt``: fine-tune a copy of the network on
        this pair first (egoflow.test_time); ``refine_pose``: ICP from the predicted pose on the points
        judged static (egoflow.pose_refinement); ``refine_flow``: then optimise every point's flow on the pair
        (egoflow.flow_refinement). The loaded network itself is never changed."""
        from egoflow.data.dataset import draw_indices

        if points is not None and points != "all":  # "all" as `egoflow predict --points all`
            points = _whole_number(points, "points", MIN_POINTS)
        else:
            points = None
        k = self.default_iters if iters is None else _whole_number(iters, "iters", 0, MAX_ITERS)
        if refine_pose is not None and not self.decomposed:
            raise PredictionInputError(f"{self.source}: a total-flow model predicts no ego-motion to refine")
        seed = _whole_number(seed, "seed", 0, MAX_SEED)
        first, second = as_points(pc1, "pc1"), as_points(pc2, "pc2")
        g = torch.Generator().manual_seed(seed)
        rows1 = draw_indices(len(first), points, g).numpy()
        rows2 = draw_indices(len(second), points, g).numpy()
        hpl1, hpl2 = to_hpl(first[rows1], frame), to_hpl(second[rows2], frame)
        from egoflow.precision import autocast

        x1, x2 = torch.from_numpy(hpl1)[None].to(self.device), torch.from_numpy(hpl2)[None].to(self.device)
        network = self.network
        if adapt is not None:  # in float32: the adaptation's gradients, then the prediction at self.precision
            from dataclasses import replace

            from egoflow.test_time import adapt as adapted_copy

            network = adapted_copy(network, x1, x2, replace(adapt, iters=k))
        with torch.no_grad(), autocast(self.precision, torch.device(self.device).type):
            out = network(x1, x2, iters=k)
        flow = out.flow[0].cpu().numpy()
        nonrigid = out.flow_nonrigid[0].cpu().numpy()
        pose = out.pose[0].detach().cpu().double().numpy()
        if refine_pose is not None:
            from egoflow.pose_refinement import refine_pose_icp, rigid_flow

            refined, pose, _ = refine_pose_icp(hpl1, hpl2, flow, nonrigid, pose, refine_pose)
            flow = refined.astype(np.float32)
            nonrigid = (refined - rigid_flow(hpl1.astype(np.float64), pose)).astype(np.float32)
        if refine_flow is not None:
            from egoflow.flow_refinement import refine_flow as refined_flow

            ego = flow - nonrigid  # the pose's rigid flow stays; the refinement changes the non-rigid part
            flow = refined_flow(hpl1, hpl2, flow, refine_flow).astype(np.float32)
            nonrigid = flow - ego
        return FlowPrediction(flow=from_hpl(flow, frame), ego_flow=from_hpl(flow - nonrigid, frame),
                              nonrigid_flow=from_hpl(nonrigid, frame), pose=pose_from_hpl(pose, frame),
                              iters=k if self.decomposed else 0, frame=frame, indices=rows1.astype(np.int64),
                              decomposed=self.decomposed)
