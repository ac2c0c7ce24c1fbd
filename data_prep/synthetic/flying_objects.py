"""FlyingThings3D-like scenes: many randomly shaped objects flying independently in front of a room.

What FlyingThings3D is, measured on its train pairs after the 35 m cut: static share
median 0.62 (0.00-0.91), camera rotation median 2.5° (0.2-8.3°), translation median 0.20 m
(0.03-1.9 m). Here a static room (floor, a back wall 20-40 m ahead, side walls, ceiling and a wall
behind, so every pixel sees a surface) holds 10-25 boxes, spheres and cylinders of 0.3-3 m placed
3-30 m in front of the camera (log-uniform, so many are near and occlude much of the view), each
with its own 6-DoF motion per frame (rotation up to 10°, translation up to 1 m). The camera's
per-frame rotation angle and translation length are log-normal with the real medians and broad
tails; their axes and directions are uniform on the sphere. A back wall beyond 35 m leaves only
the floor as static, which gives the pairs with little or no static point.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from egoflow.data_prep.synthetic.camera import FT3D_FULL, cv_to_world
from egoflow.data_prep.synthetic.layouts import CameraPath, Scene, colour
from egoflow.data_prep.synthetic.world import Box, Cylinder, Plane, Solid, Sphere, World

CAMERA_ROTATION_DEG = (2.5, 0.75, 0.2, 9.0)  # log-normal median, σ of the log, truncation low / high
CAMERA_TRANSLATION_M = (0.2, 1.0, 0.03, 2.0)
OBJECTS = (10, 25)
OBJECT_SIZE_M = (0.3, 3.0)  # extent of each box side, sphere diameter, cylinder diameter and length
OBJECT_DEPTH_M = (3.0, 30.0)  # depth in the camera at the scene's middle frame
OBJECT_ROTATION_DEG = (4.0, 10.0)  # per frame, uniform
OBJECT_TRANSLATION_M = (0.5, 1.0)  # per frame, uniform
MIN_MOVE_M = 0.1  # every point of a moving object moves at least this far per frame (twice the 5 cm test)
BACK_WALL_M = (20.0, 40.0)
# Half the field of view, as tangents, of the FlyingThings3D camera (every pair size keeps it).
TAN_HALF_W = FT3D_FULL.width / 2 / FT3D_FULL.focal
TAN_HALF_H = FT3D_FULL.height / 2 / FT3D_FULL.focal


def truncated_log_normal(rng: np.random.Generator, median: float, sigma: float, low: float, high: float,
                         size: int | None = None) -> np.ndarray | float:
    """Log-normal draws with the given median, redrawn until inside [low, high]."""
    count = 1 if size is None else size
    out = np.empty(0)
    while out.size < count:
        draws = median * np.exp(sigma * rng.standard_normal(2 * count))
        out = np.concatenate([out, draws[(draws >= low) & (draws <= high)]])
    return float(out[0]) if size is None else out[:count]


def unit_vector(rng: np.random.Generator) -> np.ndarray:
    """Uniform on the sphere."""
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def log_uniform(rng: np.random.Generator, low: float, high: float, size=None):
    return np.exp(rng.uniform(np.log(low), np.log(high), size))


def camera_motion(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame camera spin (world rotation vector, radians) and velocity (metres per frame)."""
    angle = np.deg2rad(truncated_log_normal(rng, *CAMERA_ROTATION_DEG))
    length = truncated_log_normal(rng, *CAMERA_TRANSLATION_M)
    return angle * unit_vector(rng), length * unit_vector(rng)


def flying_objects_scene(rng: np.random.Generator, duration: float) -> Scene:
    """A room, 10-25 flying objects and a freely moving camera; ``duration`` is the number of frames
    after the first. Objects are placed in view of the camera at the scene's middle frame."""
    spin, velocity = camera_motion(rng)
    middle = duration / 2
    yaw = float(rng.uniform(-np.pi, np.pi))
    forward = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    right = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    # Mostly looking slightly down, so the floor is often in view; a little roll.
    tilt = np.deg2rad(rng.uniform(-10.0, 4.0)) * right + np.deg2rad(rng.uniform(-5.0, 5.0)) * forward
    # Keep the whole path above the floor and inside the room.
    travel = middle * float(np.linalg.norm(velocity))
    centre = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), 1.5 + travel + rng.uniform(0.0, 4.0)])
    camera = CameraPath(yaw0=yaw, yaw_rate=0.0, start=tuple(float(c) for c in centre - middle * velocity),
                        velocity=tuple(float(v) for v in velocity), tilt=tuple(float(a) for a in tilt),
                        spin=tuple(float(w) for w in spin))
    room = _room(rng, centre, forward, right, travel)
    c2w = camera.c2w(middle)
    solids = tuple(_flying_object(rng, c2w, middle) for _ in range(int(rng.integers(OBJECTS[0], OBJECTS[1] + 1))))
    return Scene(World(solids, planes=room), camera)


def _room(rng: np.random.Generator, centre: np.ndarray, forward: np.ndarray, right: np.ndarray,
          travel: float) -> tuple[Plane, ...]:
    """Static walls around the camera's path: the back wall 20-40 m ahead, the others beyond the path."""
    back = float(rng.uniform(*BACK_WALL_M))
    side = back + travel
    rear = 10.0 + travel
    up = np.array([0.0, 0.0, 1.0])
    walls = [(centre + back * forward, -forward), (centre - rear * forward, forward),
             (centre + side * right, -right), (centre - side * right, right),
             (np.array([centre[0], centre[1], centre[2] + 15.0 + travel]), -up)]
    return tuple(Plane(tuple(float(c) for c in at), tuple(float(c) for c in normal), colour(rng))
                 for at, normal in walls)


def _flying_object(rng: np.random.Generator, c2w: np.ndarray, middle: float) -> Solid:
    """One object in view of the camera ``c2w`` at frame ``middle``."""
    depth = float(rng.uniform(*OBJECT_DEPTH_M))
    # Centred anywhere in the middle 90% of the image.
    cv = np.array([rng.uniform(-0.9, 0.9) * TAN_HALF_W * depth, rng.uniform(-0.9, 0.9) * TAN_HALF_H * depth, depth])
    velocity = rng.uniform(*OBJECT_TRANSLATION_M) * unit_vector(rng)
    centre = tuple(float(c) for c in cv_to_world(c2w, cv[None])[0] - middle * velocity)
    rotation = np.deg2rad(rng.uniform(*OBJECT_ROTATION_DEG)) * unit_vector(rng)
    look = dict(colour=colour(rng), tilt=tuple(float(a) for a in rng.uniform(-np.pi, np.pi) * unit_vector(rng)))
    kind = int(rng.integers(3))
    if kind == 0:
        shape, size = Box, (tuple(float(h) for h in log_uniform(rng, *OBJECT_SIZE_M, 3) / 2),)
    elif kind == 1:
        shape, size = Sphere, (float(log_uniform(rng, *OBJECT_SIZE_M)) / 2,)
    else:
        shape, size = Cylinder, tuple(float(r) for r in log_uniform(rng, *OBJECT_SIZE_M, 2) / 2)
    solid = shape(centre, *size, **look, velocity=tuple(float(v) for v in velocity))
    # A point at distance r from the centre moves at least |v| - 2 sin(θ/2)·r: cap θ so that every
    # point of the object moves by MIN_MOVE or more, and the static mask is exactly the 5 cm test.
    reach = 2.0 * np.sqrt(solid.bound2)
    cap = 2.0 * np.arcsin(min(1.0, (np.linalg.norm(velocity) - MIN_MOVE_M) / reach))
    angle = float(np.linalg.norm(rotation))
    if angle > cap:
        rotation = rotation * (cap / angle)
    return dataclasses.replace(solid, spin=tuple(float(w) for w in rotation))
