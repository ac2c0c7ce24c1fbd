"""An analytic world of a ground plane and boxes, and vectorised ray casting into it.

Every surface is either the ground plane z = 0 or an oriented box; walls are thin
boxes. A box may move rigidly from frame to frame; its pose at frame k is
``translation(centre + k·velocity) · Rz(yaw + k·yaw_rate)``, so the motion between
any two frames is known exactly. Rays are cast for all pixels at once; the only
Python loop runs over the (few) primitives.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from data_prep.synthetic.poses import apply, invert, rigid, rot_z

# A ray parameter below this is treated as starting on (not hitting) a surface.
T_MIN = 1e-9


@dataclass(frozen=True)
class Box:
    """An oriented box; ``moving`` boxes are the independently moving rigid objects."""

    centre: tuple[float, float, float]
    half_size: tuple[float, float, float]
    colour: tuple[float, float, float]
    yaw: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world metres per frame
    yaw_rate: float = 0.0  # radians per frame

    @property
    def moving(self) -> bool:
        return any(v != 0.0 for v in self.velocity) or self.yaw_rate != 0.0

    def pose(self, frame: float) -> np.ndarray:
        """World-from-box transform at ``frame``."""
        centre = np.asarray(self.centre) + frame * np.asarray(self.velocity)
        return rigid(rot_z(self.yaw + frame * self.yaw_rate), centre)

    def motion(self, frame_from: float, frame_to: float) -> np.ndarray:
        """World transform M taking the box's points at ``frame_from`` to ``frame_to``."""
        return self.pose(frame_to) @ invert(self.pose(frame_from))


@dataclass(frozen=True)
class World:
    """Ground plane z = 0 (optional) plus boxes. Object ids: 0 static, i ≥ 1 the i-th moving box."""

    boxes: tuple[Box, ...]
    ground: bool = True
    ground_colour: tuple[float, float, float] = (0.55, 0.5, 0.45)
    object_ids: tuple[int, ...] = field(init=False)

    def __post_init__(self):
        ids, next_id = [], 1
        for box in self.boxes:
            ids.append(next_id if box.moving else 0)
            next_id += box.moving
        object.__setattr__(self, "object_ids", tuple(ids))

    @property
    def moving_boxes(self) -> dict[int, Box]:
        return {oid: box for oid, box in zip(self.object_ids, self.boxes) if oid > 0}

    def point_motion(self, object_id: np.ndarray, points: np.ndarray, frame_from: float,
                     frame_to: float) -> np.ndarray:
        """Where world points of the given objects are at ``frame_to`` (static ones stay put)."""
        moved = points.copy()
        for oid, box in self.moving_boxes.items():
            sel = object_id == oid
            moved[sel] = apply(box.motion(frame_from, frame_to), points[sel])
        return moved


@dataclass
class Hits:
    """Per-ray result: parameter t (inf = miss), primitive (−1 miss, 0 ground, i the (i−1)-th box),
    object id (−1 miss, 0 static, ≥ 1 moving box), world normal."""

    t: np.ndarray
    primitive: np.ndarray
    object_id: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.primitive >= 0


def cast_rays(world: World, frame: float, origins: np.ndarray, directions: np.ndarray) -> Hits:
    """Nearest intersection of rays o + t·d (t > 0) with the world at ``frame``.

    ``origins`` is (3,) (one camera centre) or (n, 3), ``directions`` (n, 3); directions need not be unit.
    Each box is first tested against its bounding sphere, so the exact slab test runs only on the
    rays that can hit it. Internally coordinates are rows of (3, n) arrays: per-axis work is then
    on contiguous vectors, which numpy handles far faster than reductions over a length-3 axis.
    """
    n = len(directions)
    single_origin = np.ndim(origins) == 1
    o = np.asarray(origins, dtype=np.float64).reshape(3, 1) if single_origin else np.ascontiguousarray(origins.T)
    d = np.ascontiguousarray(directions.T, dtype=np.float64)
    t = np.full(n, np.inf)
    primitive = np.full(n, -1, dtype=np.int32)
    normal = np.zeros((3, n))
    length2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if world.ground:
            t_ground = -o[2] / d[2]
            sel = (d[2] < 0) & (t_ground > T_MIN)
            t[sel] = t_ground[sel]
            primitive[sel] = 0
            normal[2, sel] = 1.0
        for index, box in enumerate(world.boxes, start=1):
            pose = box.pose(frame)
            rot, centre = pose[:3, :3], pose[:3, 3:]
            half = np.asarray(box.half_size)
            radius2 = float(half @ half)
            to_centre = centre - o
            if single_origin:
                along = to_centre[0, 0] * d[0] + to_centre[1, 0] * d[1] + to_centre[2, 0] * d[2]
            else:
                along = (d * to_centre).sum(axis=0)
            centre2 = (to_centre * to_centre).sum(axis=0)
            reach = (centre2 - along**2 / length2 <= radius2) & ((along > 0) | (centre2 <= radius2))
            everything = bool(reach.all())  # walls: skip the gathers
            rays = np.arange(n) if everything else np.flatnonzero(reach)
            if rays.size == 0:
                continue
            # Ray in box coordinates (Rᵀ applied to the columns); axis-aligned boxes need no rotation.
            ray_o = o if single_origin or everything else o[:, rays]
            ray_d = d if everything else d[:, rays]
            aligned = np.array_equal(rot, np.eye(3))
            local_o = (ray_o - centre) if aligned else rot.T @ (ray_o - centre)
            local_d = ray_d.copy() if aligned else rot.T @ ray_d
            local_d[local_d == 0.0] = 1e-300
            inv = 1.0 / local_d
            t_a = (-half[:, None] - local_o) * inv
            t_b = (half[:, None] - local_o) * inv
            t_near = np.minimum(t_a, t_b)
            t_far = np.maximum(t_a, t_b)
            t_enter = np.maximum(np.maximum(t_near[0], t_near[1]), t_near[2])
            t_exit = np.minimum(np.minimum(t_far[0], t_far[1]), t_far[2])
            sel = (t_enter <= t_exit) & (t_enter > T_MIN) & (t_enter < (t if everything else t[rays]))
            if not sel.any():
                continue
            # The entry face is the axis whose near slab is entered last.
            axis = np.argmax(t_near[:, sel], axis=0)
            columns = np.flatnonzero(sel)
            local_n = np.zeros((3, columns.size))
            local_n[axis, np.arange(columns.size)] = -np.sign(local_d[axis, columns])
            chosen = rays[sel]
            t[chosen] = t_enter[sel]
            primitive[chosen] = index
            normal[:, chosen] = rot @ local_n
    ids = np.asarray((-1, 0) + world.object_ids, dtype=np.int32)
    return Hits(t=t, primitive=primitive, object_id=ids[primitive + 1], normal=np.ascontiguousarray(normal.T))
