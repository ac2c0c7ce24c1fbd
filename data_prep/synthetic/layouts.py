"""Random but reproducible worlds and camera paths: street scenes (ground, walls, a few moving boxes) and KITTI-like.

World time runs from 0 at a scene's first frame. Every draw comes from the
``numpy.random.Generator`` passed in, so a seed fixes the scene completely.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egoflow.data_prep.synthetic.poses import camera_to_world, rotation_about
from egoflow.data_prep.synthetic.world import Box, World


@dataclass(frozen=True)
class CameraPath:
    """Left camera c2w at world time τ: yaw = yaw0 + τ·yaw_rate, position = start + τ·velocity, the
    orientation then turned by Exp(τ·spin)·Exp(tilt) (world rotation vectors), so that the motion
    from any frame to the next turns by |spin| (with no yaw rate) and moves by |velocity|."""

    yaw0: float
    yaw_rate: float
    start: tuple[float, float, float]
    velocity: tuple[float, float, float]
    tilt: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def c2w(self, time: float) -> np.ndarray:
        c2w = camera_to_world(self.yaw0 + time * self.yaw_rate,
                              np.asarray(self.start) + time * np.asarray(self.velocity))
        # Only multiplied in when set, so that yaw-only paths keep their exact matrices.
        if any(a != 0.0 for a in self.tilt) or any(w != 0.0 for w in self.spin):
            c2w[:3, :3] = rotation_about(time * np.asarray(self.spin)) @ rotation_about(self.tilt) @ c2w[:3, :3]
        return c2w

    def heading(self, time: float) -> np.ndarray:
        """World direction the camera looks along (horizontal)."""
        yaw = self.yaw0 + time * self.yaw_rate
        return np.array([-np.sin(yaw), np.cos(yaw), 0.0])


@dataclass(frozen=True)
class Scene:
    world: World
    camera: CameraPath


def colour(rng: np.random.Generator) -> tuple[float, float, float]:
    return tuple(float(c) for c in rng.uniform(0.15, 0.95, 3))


def _ahead(camera: CameraPath, time: float, distance: float, lateral: float, height: float) -> tuple:
    """A world point ``distance`` ahead of and ``lateral`` to the right of the camera at ``time``."""
    forward = camera.heading(time)
    right = np.array([forward[1], -forward[0], 0.0])
    base = np.asarray(camera.c2w(time)[:3, 3])
    point = base + distance * forward + lateral * right
    return float(point[0]), float(point[1]), float(height)


def street_scene(rng: np.random.Generator, duration: float) -> Scene:
    """Ground, a back wall ~30 m ahead with a recess to ~48 m (depth > 35), static boxes at varied
    depths, and 2-3 flying boxes with their own translation and yaw; the camera moves ~0.5 m and
    turns ~1° per frame. ``duration`` is the number of frames after the first."""
    camera = CameraPath(
        yaw0=float(np.deg2rad(rng.uniform(-5, 5))),
        yaw_rate=float(np.deg2rad(rng.uniform(0.5, 1.5) * rng.choice([-1, 1]))),
        start=(float(rng.uniform(-1, 1)), float(rng.uniform(-2, 0)), float(rng.uniform(1.4, 1.8))),
        velocity=(float(rng.uniform(-0.1, 0.1)), float(rng.uniform(0.4, 0.6)), float(rng.uniform(-0.02, 0.02))),
    )
    wall_y = camera.start[1] + 30.0
    gap_centre = camera.start[0] + rng.choice([-1, 1]) * rng.uniform(3.0, 7.0)
    gap_half = 3.0
    grey = (0.7, 0.7, 0.72)
    left_half = (gap_centre - gap_half + 80.0) / 2
    right_half = (80.0 - gap_centre - gap_half) / 2
    boxes = [
        Box((gap_centre - gap_half - left_half, wall_y + 0.5, 12.0), (left_half, 0.5, 12.0), grey),
        Box((gap_centre + gap_half + right_half, wall_y + 0.5, 12.0), (right_half, 0.5, 12.0), grey),
        Box((gap_centre, wall_y + 18.5, 20.0), (80.0, 0.5, 20.0), (0.5, 0.55, 0.7)),  # behind the recess
    ]
    for _ in range(int(rng.integers(3, 6))):
        half = rng.uniform(0.3, 1.3, 3)
        distance = rng.uniform(6.0, 25.0)
        on_ground = rng.random() < 0.6
        height = half[2] if on_ground else rng.uniform(half[2] + 0.5, 5.0)
        centre = _ahead(camera, duration, distance, rng.uniform(-0.45, 0.45) * distance, height)
        boxes.append(Box(centre, tuple(half), colour(rng), yaw=float(rng.uniform(0, np.pi))))
    for _ in range(int(rng.integers(2, 4))):
        half = rng.uniform(0.3, 0.75, 3)
        velocity = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1))
        distance = rng.uniform(4.0, 10.0) + 0.3 * duration
        centre = _ahead(camera, duration / 2, distance, rng.uniform(-0.35, 0.35) * distance,
                        rng.uniform(1.0, 3.5))
        start = tuple(float(c - duration / 2 * v) for c, v in zip(centre, velocity))
        boxes.append(Box(start, tuple(half), colour(rng), yaw=float(rng.uniform(0, np.pi)),
                         velocity=tuple(float(v) for v in velocity),
                         yaw_rate=float(np.deg2rad(rng.uniform(-5, 5)))))
    return Scene(World(tuple(boxes)), camera)


KITTI_CAMERA_HEIGHT = 1.65


def kitti_scene(rng: np.random.Generator) -> Scene:
    """Road scene: ground at 1.65 m below the camera, a 3 m wall 30 m ahead (sky above it),
    static posts and blocks at the sides, one car crossing laterally; ego-motion ~1 m forward
    and ~1° yaw between the two frames."""
    yaw_rate = float(np.deg2rad(rng.uniform(0.7, 1.3) * rng.choice([-1, 1])))
    forward = float(rng.uniform(0.8, 1.2))
    # Move along the mean heading of the two frames.
    camera = CameraPath(yaw0=0.0, yaw_rate=yaw_rate, start=(0.0, 0.0, KITTI_CAMERA_HEIGHT),
                        velocity=(-forward * float(np.sin(yaw_rate / 2)), forward * float(np.cos(yaw_rate / 2)), 0.0))
    boxes = [Box((0.0, 30.5, 1.5), (25.0, 0.5, 1.5), (0.65, 0.6, 0.55))]
    for side in (-1, 1):
        for distance in rng.uniform(6.0, 26.0, int(rng.integers(2, 4))):
            half = (float(rng.uniform(0.3, 2.0)), float(rng.uniform(0.3, 2.0)), float(rng.uniform(0.8, 3.0)))
            lateral = side * (rng.uniform(2.5, 6.0) + half[0])
            boxes.append(Box((float(lateral), float(distance), half[2]), half, colour(rng)))
    car_half = (2.0, 0.9, 0.75)
    car_distance = float(rng.uniform(9.0, 15.0))
    car_speed = float(rng.uniform(0.3, 0.8) * rng.choice([-1, 1]))
    boxes.append(Box((float(rng.uniform(-1.0, 1.0)), car_distance, car_half[2] + 0.15), car_half,
                     (0.8, 0.1, 0.1), velocity=(car_speed, 0.0, 0.0)))
    return Scene(World(tuple(boxes)), camera)
