"""Rendering a camera view and the exact scene flow from one frame to the next.

The first view is ray cast per pixel; each hit point is moved with its object
(static points stay put) and projected into the second camera. Occlusion is
decided by casting the exact ray from the second camera towards the moved point
(a z-buffer test at the sub-pixel position, so sloped surfaces do not flicker).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egoflow.data_prep.synthetic.camera import Intrinsics, pixel_rays, project, world_to_cv
from egoflow.data_prep.synthetic.world import World, cast_rays

# A point counts as occluded when something is nearer than it by more than this (metres).
OCCLUSION_TOLERANCE = 0.01
LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


@dataclass
class View:
    """One rendered camera view; every array is (H, W[, 3]). Misses have depth inf, ids −1."""

    depth: np.ndarray
    world_points: np.ndarray
    object_id: np.ndarray
    primitive: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.primitive >= 0


@dataclass
class FlowTruth:
    """Exact geometry of the first view's pixels in the second frame; all (H, W[, 3]) float64."""

    view: View  # the first view
    cv1: np.ndarray  # pixel's point in camera 1, OpenCV axes (NaN for misses)
    cv2: np.ndarray  # the same point, moved with its object, in camera 2, OpenCV axes
    flow_uv: np.ndarray  # (u2 − u, v2 − v)
    out_of_view: np.ndarray  # projects outside the second image, or behind the camera
    occluded: np.ndarray  # hidden in the second view (includes out_of_view)


def render_view(world: World, frame: float, intr: Intrinsics, c2w: np.ndarray) -> View:
    rays = pixel_rays(intr, c2w)
    hits = cast_rays(world, frame, c2w[:3, 3], rays)
    shape = (intr.height, intr.width)
    points = np.full(rays.shape, np.nan)
    hit = hits.hit
    points[hit] = c2w[:3, 3] + hits.t[hit, None] * rays[hit]
    return View(depth=hits.t.reshape(shape), world_points=points.reshape(shape + (3,)),
                object_id=hits.object_id.reshape(shape), primitive=hits.primitive.reshape(shape),
                normal=hits.normal.reshape(shape + (3,)))


def hidden_from(world: World, frame: float, c2w: np.ndarray, points: np.ndarray,
                tolerance: float = OCCLUSION_TOLERANCE) -> np.ndarray:
    """(n,) True where something at ``frame`` lies between camera ``c2w`` and the world ``points``
    nearer than the point by more than ``tolerance`` in depth, or the point is behind the camera."""
    depth = world_to_cv(c2w, points)[:, 2]
    towards = points - c2w[:3, 3]
    hits = cast_rays(world, frame, c2w[:3, 3], towards)
    # The point itself is at t = 1; a hit at t is (1 − t)·depth nearer.
    return ~(depth > 0) | ((1.0 - hits.t) * depth > tolerance)


def scene_flow(world: World, intr: Intrinsics, frame: float, c2w_1: np.ndarray, c2w_2: np.ndarray,
               next_frame: float | None = None) -> FlowTruth:
    """First view at ``frame`` from ``c2w_1``; its points at ``next_frame`` (default frame + 1) seen from ``c2w_2``."""
    next_frame = frame + 1 if next_frame is None else next_frame
    view = render_view(world, frame, intr, c2w_1)
    shape = view.depth.shape
    flat_points = view.world_points.reshape(-1, 3)
    hit = view.hit.ravel()
    moved = world.point_motion(view.object_id.ravel(), flat_points, frame, next_frame)
    cv1 = world_to_cv(c2w_1, flat_points)
    cv2 = world_to_cv(c2w_2, moved)
    u2, v2, z2 = project(intr, cv2)
    u, v = intr.pixel_grid()
    flow_uv = np.stack([u2.reshape(shape) - u, v2.reshape(shape) - v], axis=-1)
    out_of_view = ~(z2 > 0) | (u2 < -0.5) | (u2 > intr.width - 0.5) | (v2 < -0.5) | (v2 > intr.height - 0.5)
    occluded = out_of_view.copy()
    occluded[hit] |= hidden_from(world, next_frame, c2w_2, moved[hit])
    return FlowTruth(view=view, cv1=cv1.reshape(shape + (3,)), cv2=cv2.reshape(shape + (3,)),
                     flow_uv=flow_uv, out_of_view=out_of_view.reshape(shape),
                     occluded=occluded.reshape(shape))


def shade(world: World, view: View, sky=(0.6, 0.75, 0.95)) -> np.ndarray:
    """RGB uint8 image: Lambert shading of flat colours, a checkerboard on the ground."""
    colours = np.array(world.colours + [sky])
    base = colours[view.primitive]  # primitive −1 (miss) picks the last row: sky
    lambert = 0.35 + 0.65 * np.clip(view.normal @ LIGHT, 0.0, 1.0)
    ground = view.primitive == 0
    checker = (np.floor(view.world_points[..., 0]) + np.floor(view.world_points[..., 1])) % 2
    lambert = np.where(ground, lambert * np.where(checker == 0, 1.0, 0.75), lambert)
    lambert = np.where(view.hit, lambert, 1.0)
    return np.clip(base * lambert[..., None] * 255.0 + 0.5, 0, 255).astype(np.uint8)
