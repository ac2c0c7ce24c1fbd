"""A KITTI Scene Flow 2015 training tree rendered from analytic road scenes (docs/DATA_SPEC.md §C, §D3).

Each scene: ground 1.65 m below the camera, a wall 30 m ahead with sky above it, static blocks
at the sides, one car (obj_map = 1) crossing laterally, ego-motion ~1 m forward and ~1° yaw.
The rendered camera is camera 2 (image_2); its P_rect_02 carries the 0.06·f offset term, so
a converter that back-projects with it lands in a frame 0.06 m to the left of camera 2.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egoflow.data_prep.io.calib import write_calib_cam_to_cam
from egoflow.data_prep.io.kitti_png import write_kitti_disparity, write_kitti_flow
from egoflow.data_prep.io.label_png import write_obj_map
from egoflow.data_prep.io.rgb_png import write_rgb
from egoflow.data_prep.io.files import write_atomic
from egoflow.data_prep.synthetic.camera import KITTI_FULL, KITTI_SMALL, Intrinsics
from egoflow.data_prep.synthetic.flyingthings_tree import resolve_intrinsics
from egoflow.data_prep.synthetic.layouts import kitti_scene
from egoflow.data_prep.synthetic.poses import relative_pose_hpl
from egoflow.data_prep.synthetic.render import render_view, scene_flow, shade

# The disparity baseline hpl assumes (docs/DATA_SPEC.md §C3); disparities are written with it so that
# its Z = f·0.54/d reproduces the rendered depth up to quantisation.
DISPARITY_BASELINE = 0.54
MAX_DEPTH = 80.0  # beyond this the fixture marks disparity invalid (§D3)
CAM0_OFFSET = 0.06  # P_rect_02[0, 3] / f
CALIB_TIME = "09-Jan-2012 13:57:47"


@dataclass
class KittiScene:
    """Truth for one scene. ``pose_hpl`` maps camera-2 points at frame 10 to frame 11, HPL axes."""

    index: int
    kept: bool  # its train_mapping.txt line is non-empty
    pose_hpl: np.ndarray
    p_rect_02: np.ndarray  # (3, 4)
    depth: np.ndarray  # (H, W) frame-10 depth, inf for sky
    object_id: np.ndarray  # (H, W) −1 sky, 0 static, 1 the car
    car_motion: np.ndarray  # world motion of the car, frame 10 -> 11
    c2w_10: np.ndarray
    c2w_11: np.ndarray

    @property
    def name(self) -> str:
        return f"{self.index:06d}"


@dataclass
class KittiTruth:
    root: Path
    intrinsics: Intrinsics
    scenes: list[KittiScene]

    @property
    def kept_indices(self) -> list[int]:
        return [scene.index for scene in self.scenes if scene.kept]


def as_calib(values) -> np.ndarray:
    """Values exactly as calib_cam_to_cam ("%.6e") holds them, so files and truth agree bit for bit."""
    values = np.asarray(values, dtype=np.float64)
    return np.array([float("%.6e" % v) for v in values.ravel()]).reshape(values.shape)


def p_rect(intr: Intrinsics, offset: float) -> np.ndarray:
    """Rectified projection with the x offset term ``offset``·f (P_rect_0k of calib_cam_to_cam), as stored."""
    return as_calib([[intr.focal, 0.0, intr.cx, offset * intr.focal],
                     [0.0, intr.focal, intr.cy, 0.0],
                     [0.0, 0.0, 1.0, 0.0]])


def calib_entries(intr: Intrinsics) -> dict[str, str | np.ndarray]:
    """The full calib_cam_to_cam key set; per-camera offsets as in the real files (cam 0 at 0)."""
    size = np.array([intr.width, intr.height], dtype=np.float64)
    entries: dict[str, str | np.ndarray] = {"calib_time": CALIB_TIME, "corner_dist": np.array([0.0995])}
    for cam, offset in (("00", 0.0), ("01", -0.5372), ("02", CAM0_OFFSET), ("03", -0.4727)):
        entries[f"S_{cam}"] = size
        entries[f"K_{cam}"] = intr.matrix
        entries[f"D_{cam}"] = np.zeros(5)
        entries[f"R_{cam}"] = np.eye(3)
        entries[f"T_{cam}"] = np.array([offset, 0.0, 0.0])
        entries[f"S_rect_{cam}"] = size
        entries[f"R_rect_{cam}"] = np.eye(3)
        entries[f"P_rect_{cam}"] = p_rect(intr, offset)
    return entries


def mapping_line(index: int) -> str:
    """train_mapping.txt line: empty for index 1 (and every 4th after), else a raw-drive frame."""
    if index % 4 == 1:
        return ""
    return f"2011_09_26 2011_09_26_drive_{index + 1:04d}_sync {10 * index + 5:010d}"


def render_kitti_tree(out: Path, *, seed: int = 0, num_scenes: int = 3, size: str | Intrinsics | tuple = "small",
                      progress: Callable[[int, int], None] | None = None) -> KittiTruth:
    """Write ``out/data_scene_flow/training/…``, ``out/data_scene_flow_calib/…`` and the devkit mapping."""
    out = Path(out)
    intr = resolve_intrinsics(size, KITTI_SMALL, KITTI_FULL)
    # Render with the intrinsics the calibration file will hold.
    focal, cx, cy = as_calib([intr.focal, intr.cx, intr.cy])
    intr = Intrinsics(intr.width, intr.height, float(focal), float(cx), float(cy))
    training = out / "data_scene_flow" / "training"
    scenes = []
    for index in range(num_scenes):
        scenes.append(_render_scene(training, out, index, np.random.default_rng([seed, index]), intr))
        if progress is not None:
            progress(index + 1, num_scenes)
    lines = "".join(mapping_line(i) + "\n" for i in range(num_scenes))
    write_atomic(out / "devkit" / "mapping" / "train_mapping.txt", lines.encode("ascii"))
    return KittiTruth(root=out, intrinsics=intr, scenes=scenes)


def _render_scene(training: Path, out: Path, index: int, rng: np.random.Generator, intr: Intrinsics) -> KittiScene:
    scene = kitti_scene(rng)
    c2w_10, c2w_11 = scene.camera.c2w(0.0), scene.camera.c2w(1.0)
    truth = scene_flow(scene.world, intr, 0.0, c2w_10, c2w_11)
    view = truth.view
    name = f"{index:06d}"
    hit = view.hit
    z1, z2 = view.depth, truth.cv2[..., 2]
    scale = intr.focal * DISPARITY_BASELINE
    valid_0 = hit & (z1 <= MAX_DEPTH)
    valid_1 = hit & (z2 > 0) & (z2 <= MAX_DEPTH)
    with np.errstate(divide="ignore", invalid="ignore"):
        disp_0 = np.where(valid_0, scale / z1, 0.0)
        disp_1 = np.where(valid_1, scale / z2, 0.0)
    valid_flow = hit & (z2 > 0)
    flow = np.where(valid_flow[..., None], truth.flow_uv, 0.0)
    write_kitti_disparity(training / "disp_occ_0" / f"{name}_10.png", disp_0, valid_0)
    write_kitti_disparity(training / "disp_occ_1" / f"{name}_10.png", disp_1, valid_1)
    write_kitti_flow(training / "flow_occ" / f"{name}_10.png", flow, valid_flow)
    write_obj_map(training / "obj_map" / f"{name}_10.png", np.maximum(view.object_id, 0).astype(np.uint8))
    write_rgb(training / "image_2" / f"{name}_10.png", shade(scene.world, view))
    write_rgb(training / "image_2" / f"{name}_11.png", shade(scene.world, render_view(scene.world, 1.0, intr, c2w_11)))
    calib = out / "data_scene_flow_calib" / "training" / "calib_cam_to_cam" / f"{name}.txt"
    write_calib_cam_to_cam(calib, calib_entries(intr))
    (car,) = scene.world.moving_solids.values()
    return KittiScene(index=index, kept=mapping_line(index) != "", pose_hpl=relative_pose_hpl(c2w_10, c2w_11),
                      p_rect_02=p_rect(intr, CAM0_OFFSET), depth=z1, object_id=view.object_id,
                      car_motion=car.motion(0.0, 1.0), c2w_10=c2w_10, c2w_11=c2w_11)
