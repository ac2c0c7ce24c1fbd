"""A FlyingThings3D-subset tree with full-dataset camera data, rendered from analytic scenes.

Reproduces the layout of docs/DATA_SPEC.md §A1 (left-view items only), the camera data of
§B1 and every quirk of the fixture plan §D2:

* TRAIN/A/0000 frames 6-9, plain;
* TRAIN/A/0001 frames 6-9 with frame 9 listed unused while frame 8's into_future files exist
  (the cross-scene pose-pairing bug of §B4.1 hits subset index 6);
* TRAIN/A/0002 fully unused (camera data only);
* TRAIN/B/0000 whose camera_data.txt has no "Frame 9" block (§B4.2);
* TEST/A/0000 frames 6-8;
* NaN in a few pixels of train 0000000's .flo, a wall recess beyond 35 m.

``extra_train_scenes`` / ``extra_val_scenes`` add plain scenes (frames 6-15) as TRAIN/C/NNNN and
TEST/B/NNNN, which sort after the fixture scenes and so leave the fixture's indices unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egoflow.data_prep.io.camera_data import CameraFrame, write_camera_data
from egoflow.data_prep.io.flo import write_flo
from egoflow.data_prep.io.label_png import write_occlusion
from egoflow.data_prep.io.pfm import write_pfm
from egoflow.data_prep.io.rgb_png import write_rgb
from egoflow.data_prep.io.unused_files import UnusedEntry, write_unused_files
from egoflow.data_prep.synthetic.camera import FT3D_FULL, FT3D_SMALL, Intrinsics
from egoflow.data_prep.synthetic.layouts import Scene
from egoflow.data_prep.synthetic.poses import relative_pose_hpl, right_camera
from egoflow.data_prep.synthetic.render import hidden_from, render_view, scene_flow, shade
from egoflow.data_prep.synthetic.scenes import scene_layout
from egoflow.data_prep.synthetic.world import World

BASELINE = 1.0  # FlyingThings3D scene units (docs/DATA_SPEC.md §A3)
FIRST_FRAME = 6
NAN_PIXELS = 5
SPLIT_DIRS = {"TRAIN": "train", "TEST": "val"}


@dataclass(frozen=True)
class SceneSpec:
    """One full-dataset scene: which frames exist, which are unused, which lack a camera block."""

    split: str  # "TRAIN" or "TEST"
    letter: str
    number: int
    frames: tuple[int, ...]
    unused: frozenset[int] = frozenset()
    missing_camera: frozenset[int] = frozenset()

    @property
    def name(self) -> str:
        return f"{self.split}/{self.letter}/{self.number:04d}"


FIXTURE_SCENES = (
    SceneSpec("TRAIN", "A", 0, tuple(range(6, 10))),
    SceneSpec("TRAIN", "A", 1, tuple(range(6, 10)), unused=frozenset({9})),
    SceneSpec("TRAIN", "A", 2, tuple(range(6, 10)), unused=frozenset(range(6, 10))),
    SceneSpec("TRAIN", "B", 0, tuple(range(6, 10)), missing_camera=frozenset({9})),
    SceneSpec("TEST", "A", 0, tuple(range(6, 9))),
)


@dataclass
class SubsetFrame:
    """Truth for one subset file index. Arrays are (H, W); poses are 4x4 float64.

    ``exact_pose_hpl`` is the pose frame → frame+1 of the same scene (None without into_future);
    ``paper_pose_hpl`` is what pairing subset index i with i+1 yields (§B4.1), None where the
    reference drops the pair. ``camera_pose_listed``: both frames have camera_data blocks.
    """

    split: str  # "train" or "val"
    index: int
    scene: SceneSpec
    frame: int
    c2w_left: np.ndarray
    c2w_right: np.ndarray
    depth: np.ndarray
    object_id: np.ndarray  # 0 static, k >= 1 the k-th moving object
    disparity_occluded: np.ndarray
    world: World  # the analytic scene, at world time ``time`` for this frame
    time: float
    next_c2w_left: np.ndarray | None = None
    has_into_future: bool = False
    exact_pose_hpl: np.ndarray | None = None
    paper_pose_hpl: np.ndarray | None = None
    camera_pose_listed: bool = False
    flow_occluded: np.ndarray | None = None
    object_motions: dict[int, np.ndarray] = field(default_factory=dict)  # world motion frame -> frame+1
    nan_pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))  # (v, u) rows

    @property
    def static(self) -> np.ndarray:
        return self.object_id == 0

    @property
    def source(self) -> str:
        if self.has_into_future:
            return f"{self.scene.name} frame {self.frame}->{self.frame + 1}"
        return f"{self.scene.name} frame {self.frame}"


@dataclass
class FlyingThingsTruth:
    root: Path
    intrinsics: Intrinsics
    baseline: float
    scenes: tuple[SceneSpec, ...]
    frames: dict[tuple[str, int], SubsetFrame]

    def indices(self, split: str, kind: str) -> list[int]:
        """Subset indices of ``split`` with ``kind`` in: "frames", "into_future" (HPLFlowNet's pairs),
        "exact_pose" (pose from the scene's own next frame), "paper_pose" (pose from index i+1),
        "paper_wrong_pose" (the cross-scene pairs), "missing_pose" (into_future but no camera block)."""
        rows = [f for (s, _), f in sorted(self.frames.items()) if s == split]
        tests = {
            "frames": lambda f: True,
            "into_future": lambda f: f.has_into_future,
            "exact_pose": lambda f: f.has_into_future and f.camera_pose_listed,
            "paper_pose": lambda f: f.paper_pose_hpl is not None,
            "paper_wrong_pose": lambda f: f.paper_pose_hpl is not None
            and not (f.camera_pose_listed and np.allclose(f.paper_pose_hpl, f.exact_pose_hpl, atol=1e-9)),
            "missing_pose": lambda f: f.has_into_future and not f.camera_pose_listed,
        }
        return [f.index for f in rows if tests[kind](f)]

    def counts(self, split: str) -> dict[str, int]:
        kinds = ("frames", "into_future", "exact_pose", "paper_pose", "paper_wrong_pose", "missing_pose")
        return {kind: len(self.indices(split, kind)) for kind in kinds}


def resolve_intrinsics(size: str | Intrinsics | tuple, small: Intrinsics, full: Intrinsics) -> Intrinsics:
    """"small", "full", an Intrinsics, or a (width, height, focal, cx, cy) tuple."""
    if isinstance(size, Intrinsics):
        return size
    if isinstance(size, str):
        if size not in ("small", "full"):
            raise ValueError(f"size must be 'small', 'full' or (width, height, focal, cx, cy), got {size!r}")
        return small if size == "small" else full
    width, height, focal, cx, cy = size
    return Intrinsics(int(width), int(height), float(focal), float(cx), float(cy))


def as_stored(matrix: np.ndarray) -> np.ndarray:
    """The matrix exactly as camera_data.txt ("%.12g") holds it, so files and truth agree bit for bit."""
    return np.array([float("%.12g" % v) for v in matrix.ravel()]).reshape(matrix.shape)


def all_scenes(extra_train: int, extra_val: int) -> tuple[SceneSpec, ...]:
    frames = tuple(range(FIRST_FRAME, FIRST_FRAME + 10))
    extra = [SceneSpec("TRAIN", "C", n, frames) for n in range(extra_train)]
    extra += [SceneSpec("TEST", "B", n, frames) for n in range(extra_val)]
    return FIXTURE_SCENES + tuple(extra)


def _scene_world(seed: int, spec: SceneSpec, layout: Callable[[np.random.Generator, float], Scene]) -> Scene:
    key = [seed, 0 if spec.split == "TRAIN" else 1, ord(spec.letter), spec.number]
    return layout(np.random.default_rng(key), len(spec.frames) - 1)


def render_flyingthings_tree(out: Path, *, seed: int = 0, size: str | Intrinsics | tuple = "small",
                             extra_train_scenes: int = 0, extra_val_scenes: int = 0, scenes: str = "street",
                             progress: Callable[[int, int], None] | None = None) -> FlyingThingsTruth:
    """Write ``out/subset/{train,val}/…``, ``out/camera_data/…`` and ``out/all_unused_files.txt``;
    ``scenes`` is the scene kind (egoflow.data_prep.synthetic.scenes) every scene is drawn from."""
    out = Path(out)
    intr = resolve_intrinsics(size, FT3D_SMALL, FT3D_FULL)
    layout = scene_layout(scenes)  # an unknown kind fails before anything is written
    specs = all_scenes(extra_train_scenes, extra_val_scenes)
    worlds = {spec: _scene_world(seed, spec, layout) for spec in specs}
    cameras = {spec: {k: as_stored(worlds[spec].camera.c2w(k - spec.frames[0])) for k in spec.frames}
               for spec in specs}

    unused = [UnusedEntry(spec.split, spec.letter, spec.number, view, k)
              for spec in specs for k in sorted(spec.unused) for view in ("left", "right")]
    write_unused_files(out / "all_unused_files.txt", unused)
    for spec in specs:
        blocks = {k: CameraFrame(cameras[spec][k], as_stored(right_camera(cameras[spec][k], BASELINE)))
                  for k in spec.frames if k not in spec.missing_camera}
        write_camera_data(out / "camera_data" / spec.name / "camera_data.txt", blocks)

    # Subset index = rank of (letter, scene, frame) among the split's used frames (§B3).
    order = {split: sorted(((spec.letter, spec.number, k), spec) for spec in specs if spec.split == split
                           for k in spec.frames if k not in spec.unused)
             for split in SPLIT_DIRS}
    total = sum(len(rows) for rows in order.values())
    frames: dict[tuple[str, int], SubsetFrame] = {}
    done = 0
    for split_name, rows in order.items():
        split = SPLIT_DIRS[split_name]
        for index, ((_, _, k), spec) in enumerate(rows):
            nan_rng = np.random.default_rng([seed, 99]) if (split, index) == ("train", 0) else None
            frames[(split, index)] = _render_frame(out / "subset" / split, split, index, spec, k,
                                                   worlds[spec], cameras[spec], intr, nan_rng)
            done += 1
            if progress is not None:
                progress(done, total)
        _pair_poses([frames[(split, i)] for i in range(len(rows))])
    return FlyingThingsTruth(root=out, intrinsics=intr, baseline=BASELINE, scenes=specs, frames=frames)


def _render_frame(root: Path, split: str, index: int, spec: SceneSpec, k: int, scene: Scene,
                  cameras: dict[int, np.ndarray], intr: Intrinsics,
                  nan_rng: np.random.Generator | None) -> SubsetFrame:
    name = f"{index:07d}"
    time = k - spec.frames[0]
    left = cameras[k]
    right = right_camera(left, BASELINE)
    has_next = k + 1 in cameras
    if has_next:
        truth = scene_flow(scene.world, intr, time, left, cameras[k + 1])
        view = truth.view
    else:
        view = render_view(scene.world, time, intr, left)
    if not view.hit.all():
        raise RuntimeError(f"{spec.name} frame {k}: {int((~view.hit).sum())} pixels see no surface")
    depth = view.depth
    u, _ = intr.pixel_grid()
    disparity = -intr.focal * BASELINE / depth  # stored negative, as the subset does (§A3)
    hidden_right = hidden_from(scene.world, time, right, view.world_points.reshape(-1, 3)).reshape(depth.shape)
    disparity_occluded = (u + disparity < 0) | hidden_right
    write_pfm(root / "disparity" / "left" / f"{name}.pfm", disparity.astype(np.float32))
    write_occlusion(root / "disparity_occlusions" / "left" / f"{name}.png", disparity_occluded)
    write_rgb(root / "image_clean" / "left" / f"{name}.png", shade(scene.world, view))
    frame = SubsetFrame(split=split, index=index, scene=spec, frame=k, c2w_left=left, c2w_right=right,
                        depth=depth, object_id=view.object_id, disparity_occluded=disparity_occluded,
                        world=scene.world, time=float(time))
    if not has_next:
        return frame
    z2 = truth.cv2[..., 2]
    usable = z2 > 1e-6  # behind the next camera: values are meaningless (and occluded anyway)
    flow = np.where(usable[..., None], truth.flow_uv, 0.0)
    if nan_rng is not None:  # the subset has .flo files with NaN pixels (§A2)
        picks = np.sort(nan_rng.choice(depth.size, NAN_PIXELS, replace=False))
        frame.nan_pixels = np.stack(np.divmod(picks, intr.width), axis=1)
        flow[frame.nan_pixels[:, 0], frame.nan_pixels[:, 1]] = np.nan
    disparity_change = np.where(usable, -intr.focal * BASELINE / np.where(usable, z2, 1.0) - disparity, 0.0)
    write_pfm(root / "disparity_change" / "left" / "into_future" / f"{name}.pfm", disparity_change.astype(np.float32))
    write_flo(root / "flow" / "left" / "into_future" / f"{name}.flo", flow.astype(np.float32))
    write_occlusion(root / "flow_occlusions" / "left" / "into_future" / f"{name}.png", truth.occluded)
    frame.next_c2w_left = cameras[k + 1]
    frame.has_into_future = True
    frame.flow_occluded = truth.occluded
    frame.camera_pose_listed = k not in spec.missing_camera and k + 1 not in spec.missing_camera
    frame.exact_pose_hpl = relative_pose_hpl(left, cameras[k + 1])
    frame.object_motions = {oid: solid.motion(time, time + 1) for oid, solid in scene.world.moving_solids.items()}
    return frame


def _pair_poses(rows: list[SubsetFrame]) -> None:
    """The reference's pose for pair i: camera of index i to camera of index i+1, when both are listed."""
    for this, following in zip(rows, rows[1:]):
        listed = this.frame not in this.scene.missing_camera and following.frame not in following.scene.missing_camera
        if this.has_into_future and listed:
            this.paper_pose_hpl = relative_pose_hpl(this.c2w_left, following.c2w_left)
