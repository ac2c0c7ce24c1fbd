"""An analytic world of a ground plane, rigid solids (boxes, spheres, cylinders) and static one-sided
planes, and vectorised ray casting.

Every surface is the ground plane z = 0, a solid (walls may be thin boxes) or a static plane seen
from its front (the walls of a convex room: from inside, the nearest plane hit is the wall, at a
fraction of a box's cost per ray). A solid may move
rigidly from frame to frame; its pose at frame k is
``translation(centre + k·velocity) · Exp(k·spin) · Rz(yaw + k·yaw_rate) · Exp(tilt)``, so the
motion between any two frames is known exactly (``spin`` is a world rotation vector per frame,
``tilt`` the solid's own initial orientation). Rays are cast for all pixels at once; the only
Python loop runs over the (few) solids.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from egoflow.data_prep.synthetic.poses import apply, invert, rigid, rot_z, rotation_about

# A ray parameter below this is treated as starting on (not hitting) a surface.
T_MIN = 1e-9


@dataclass(frozen=True, kw_only=True)
class RigidMotion:
    """Pose and motion of a solid from its ``centre``, ``yaw``, ``tilt``, ``velocity``, ``yaw_rate``, ``spin``.

    Keyword-only, so that each solid's own fields (``centre`` first) stay its positional ones."""

    yaw: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world metres per frame
    yaw_rate: float = 0.0  # radians per frame
    tilt: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def moving(self) -> bool:
        return any(v != 0.0 for v in self.velocity) or self.yaw_rate != 0.0 or any(w != 0.0 for w in self.spin)

    def pose(self, frame: float) -> np.ndarray:
        """World-from-solid transform at ``frame``."""
        centre = np.asarray(self.centre) + frame * np.asarray(self.velocity)
        rotation = rot_z(self.yaw + frame * self.yaw_rate)
        # Only multiplied in when set, so that yaw-only solids keep their exact matrices.
        if any(a != 0.0 for a in self.tilt):
            rotation = rotation @ rotation_about(self.tilt)
        if any(w != 0.0 for w in self.spin):
            rotation = rotation_about(frame * np.asarray(self.spin)) @ rotation
        return rigid(rotation, centre)

    def motion(self, frame_from: float, frame_to: float) -> np.ndarray:
        """World transform M taking the solid's points at ``frame_from`` to ``frame_to``."""
        return self.pose(frame_to) @ invert(self.pose(frame_from))


@dataclass(frozen=True)
class Box(RigidMotion):
    """An oriented box; ``moving`` boxes are independently moving rigid objects."""

    centre: tuple[float, float, float]
    half_size: tuple[float, float, float]
    colour: tuple[float, float, float]

    @property
    def bound2(self) -> float:
        """Squared radius of the bounding sphere."""
        half = np.asarray(self.half_size)
        return float(half @ half)

    def _slabs(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        half = np.asarray(self.half_size)
        inv = 1.0 / d
        t_a = (-half[:, None] - o) * inv
        t_b = (half[:, None] - o) * inv
        return np.minimum(t_a, t_b), np.maximum(t_a, t_b)

    def entry(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Slab test on box-frame rays (3, n) (d without zeros): the entry t, inf where missed."""
        t_near, t_far = self._slabs(o, d)
        t_enter = np.maximum(np.maximum(t_near[0], t_near[1]), t_near[2])
        t_exit = np.minimum(np.minimum(t_far[0], t_far[1]), t_far[2])
        return np.where(t_enter <= t_exit, t_enter, np.inf)

    def normal_at(self, o: np.ndarray, d: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Box-frame normals (3, n) where the rays enter; the entry face is the axis whose near slab
        is entered last."""
        axis = np.argmax(self._slabs(o, d)[0], axis=0)
        columns = np.arange(d.shape[1])
        normal = np.zeros(d.shape)
        normal[axis, columns] = -np.sign(d[axis, columns])
        return normal


@dataclass(frozen=True)
class Sphere(RigidMotion):
    centre: tuple[float, float, float]
    radius: float
    colour: tuple[float, float, float]

    @property
    def bound2(self) -> float:
        return float(self.radius**2)

    def entry(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = (d * d).sum(axis=0)
        b = (o * d).sum(axis=0)
        c = (o * o).sum(axis=0) - self.radius**2
        disc = b * b - a * c
        return np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0.0))) / a, np.inf)

    def normal_at(self, o: np.ndarray, d: np.ndarray, t: np.ndarray) -> np.ndarray:
        return (o + t * d) / self.radius


@dataclass(frozen=True)
class Cylinder(RigidMotion):
    """A closed cylinder along its local z axis."""

    centre: tuple[float, float, float]
    radius: float
    half_height: float
    colour: tuple[float, float, float]

    @property
    def bound2(self) -> float:
        return float(self.radius**2 + self.half_height**2)

    def _intervals(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
        """(side_in, side_out, cap_in, cap_out) of cylinder-frame rays."""
        # Side: the interval where x² + y² ≤ r² (all t, or none, for rays parallel to the axis).
        a = d[0] * d[0] + d[1] * d[1]
        b = o[0] * d[0] + o[1] * d[1]
        c = o[0] * o[0] + o[1] * o[1] - self.radius**2
        disc = b * b - a * c
        root = np.sqrt(np.maximum(disc, 0.0))
        parallel = a < 1e-300
        safe_a = np.where(parallel, 1.0, a)
        side_in = np.where(parallel, np.where(c <= 0, -np.inf, np.inf), (-b - root) / safe_a)
        side_out = np.where(parallel, np.where(c <= 0, np.inf, -np.inf), (-b + root) / safe_a)
        side_in = np.where(parallel | (disc >= 0), side_in, np.inf)
        side_out = np.where(parallel | (disc >= 0), side_out, -np.inf)
        # Caps: the slab |z| ≤ h (d has no zeros).
        t_a = (-self.half_height - o[2]) / d[2]
        t_b = (self.half_height - o[2]) / d[2]
        return side_in, side_out, np.minimum(t_a, t_b), np.maximum(t_a, t_b)

    def entry(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        side_in, side_out, cap_in, cap_out = self._intervals(o, d)
        t_enter = np.maximum(side_in, cap_in)
        return np.where(t_enter <= np.minimum(side_out, cap_out), t_enter, np.inf)

    def normal_at(self, o: np.ndarray, d: np.ndarray, t: np.ndarray) -> np.ndarray:
        side_in, _, cap_in, _ = self._intervals(o, d)
        point = o + t * d
        zero = np.zeros_like(t)
        return np.where(side_in >= cap_in, np.stack([point[0], point[1], zero]) / self.radius,
                        np.stack([zero, zero, -np.sign(d[2])]))


Solid = Box | Sphere | Cylinder


@dataclass(frozen=True)
class Plane:
    """A static plane through ``point``, hit only by rays travelling against its unit ``normal``."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    colour: tuple[float, float, float]


@dataclass(frozen=True)
class World:
    """Ground plane z = 0 (optional), solids, then planes. Object ids: 0 static, i ≥ 1 the i-th moving solid."""

    solids: tuple[Solid, ...]
    ground: bool = True
    ground_colour: tuple[float, float, float] = (0.55, 0.5, 0.45)
    planes: tuple[Plane, ...] = ()
    object_ids: tuple[int, ...] = field(init=False)

    def __post_init__(self):
        ids, next_id = [], 1
        for solid in self.solids:
            ids.append(next_id if solid.moving else 0)
            next_id += solid.moving
        object.__setattr__(self, "object_ids", tuple(ids))

    @property
    def colours(self) -> list[tuple[float, float, float]]:
        """Colour of every primitive in primitive order (ground, solids, planes)."""
        return [self.ground_colour] + [s.colour for s in self.solids] + [p.colour for p in self.planes]

    @property
    def moving_solids(self) -> dict[int, Solid]:
        return {oid: solid for oid, solid in zip(self.object_ids, self.solids) if oid > 0}

    def point_motion(self, object_id: np.ndarray, points: np.ndarray, frame_from: float,
                     frame_to: float) -> np.ndarray:
        """Where world points of the given objects are at ``frame_to`` (static ones stay put)."""
        moved = points.copy()
        for oid, solid in self.moving_solids.items():
            sel = object_id == oid
            moved[sel] = apply(solid.motion(frame_from, frame_to), points[sel])
        return moved


@dataclass
class Hits:
    """Per-ray result: parameter t (inf = miss), primitive (−1 miss, 0 ground, i ≤ S the (i−1)-th of the
    S solids, S + 1 + j the j-th plane), object id (−1 miss, 0 static, ≥ 1 moving solid), world normal."""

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
    Each solid is first tested against its bounding sphere, so the exact test runs only on the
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
        unit = d / np.sqrt(length2) if single_origin else None
        if world.ground:
            t_ground = -o[2] / d[2]
            sel = (d[2] < 0) & (t_ground > T_MIN)
            t[sel] = t_ground[sel]
            primitive[sel] = 0
            normal[2, sel] = 1.0
        for index, solid in enumerate(world.solids, start=1):
            pose = solid.pose(frame)
            rot, centre = pose[:3, :3], pose[:3, 3:]
            radius2 = solid.bound2
            to_centre = centre - o
            if single_origin:
                centre2 = float(to_centre[:, 0] @ to_centre[:, 0])
                if centre2 <= radius2:  # inside the bounding sphere (walls): every ray
                    reach = None
                else:
                    # A ray meets the sphere iff its unit direction projects at least sqrt(|c|² − r²) on
                    # the centre: one product per ray. Loosened a hair, as the exact test decides anyway.
                    reach = to_centre[:, 0] @ unit >= np.sqrt(centre2 - radius2) * (1.0 - 1e-9)
            else:
                along = (d * to_centre).sum(axis=0)
                centre2 = (to_centre * to_centre).sum(axis=0)
                reach = (centre2 - along**2 / length2 <= radius2) & ((along > 0) | (centre2 <= radius2))
            everything = reach is None or bool(reach.all())  # walls: skip the gathers
            rays = np.arange(n) if everything else np.flatnonzero(reach)
            if rays.size == 0:
                continue
            # Ray in solid coordinates (Rᵀ applied to the columns); axis-aligned solids need no rotation.
            ray_o = o if single_origin or everything else o[:, rays]
            ray_d = d if everything else d[:, rays]
            aligned = np.array_equal(rot, np.eye(3))
            local_o = (ray_o - centre) if aligned else rot.T @ (ray_o - centre)
            local_d = ray_d.copy() if aligned else rot.T @ ray_d
            local_d[local_d == 0.0] = 1e-300
            t_enter = solid.entry(local_o, local_d)
            sel = (t_enter > T_MIN) & (t_enter < (t if everything else t[rays]))
            if not sel.any():
                continue
            chosen = rays[sel]
            t[chosen] = t_enter[sel]
            primitive[chosen] = index
            sel_o = local_o if local_o.shape[1] == 1 else local_o[:, sel]
            normal[:, chosen] = rot @ solid.normal_at(sel_o, local_d[:, sel], t_enter[sel])
        for index, plane in enumerate(world.planes, start=len(world.solids) + 1):
            n_vec = np.asarray(plane.normal).reshape(3, 1)
            facing = (d * n_vec).sum(axis=0)
            t_plane = ((np.asarray(plane.point).reshape(3, 1) - o) * n_vec).sum(axis=0) / facing
            sel = (facing < 0) & (t_plane > T_MIN) & (t_plane < t)
            t[sel] = t_plane[sel]
            primitive[sel] = index
            normal[:, sel] = n_vec
    ids = np.asarray((-1, 0) + world.object_ids + (0,) * len(world.planes), dtype=np.int32)
    return Hits(t=t, primitive=primitive, object_id=ids[primitive + 1], normal=np.ascontiguousarray(normal.T))
