"""KITTI Scene Flow 2015 training scenes -> ``OUT/training.h5`` (schema v1), docs/DATA_SPEC.md §C.

Per scene: back-project disparity and flow into index-aligned HPL clouds, fit the ego-motion on
the static background (obj_map == 0, before ground removal: the road pins pitch and height),
remove or mark the ground, write one pair named by the 6-digit scene index.

Every input file is checked to exist, and every calibration file parsed, before anything is
written. The file is written through ``training.h5.partial`` (PairWriter): an interrupted run
keeps its finished scenes and a rerun with the same settings continues; bad input met during a
fresh run leaves no output at all. Scenes are written in index order whatever the worker count.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.calib import read_calib_cam_to_cam, rectified_image_size
from egoflow.data_prep.io.kitti_png import read_kitti_disparity, read_kitti_flow
from egoflow.data_prep.io.label_png import read_obj_map
from egoflow.data_prep.kitti import ground
from egoflow.data_prep.kitti.backproject import (MAX_DEPTH_M, PUBLISHED_BASELINE_M, RectifiedCamera, scene_points,
                                        select_rows)
from egoflow.data_prep.kitti.layout import ScenePaths, discover_scenes, find_calib_dir, training_dir
from egoflow.data_prep.kitti.summary import KittiReport, SceneSummary
from egoflow.data_prep.kitti.rigid_fit import robust_rigid_fit
from egoflow.data_prep.kitti.scenes import scene_id
from egoflow.data_prep.kitti.selection import Selection, select_scenes
from egoflow.data_prep.store.compression import parse_compression
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter, file_attributes
from egoflow.data_prep.store.output_set import OutputSet

DATASET = "kitti"
SPLIT = "training"
# A fit whose inliers are fewer than this fraction of the static points is not trusted: the
# background is then dominated by something the rigid model does not explain (unlabelled movers,
# bad depth), and the scene is written without `pose`. Synthetic and typical real scenes fit >0.9.
MIN_INLIER_FRACTION = 0.5
MIN_STATIC_POINTS = 100
# The main process writes what the workers compute, so the codec bounds the throughput (as for
# FlyingThings3D). Measured on dense 1242x375 synthetic scenes of 210k-270k points (CPU per scene,
# 2-core machine): none 4.3 ms and 24 bytes per point; lzf+shuffle 32 ms, 43 % smaller; gzip4+shuffle
# 104 ms, 60 % smaller. 142 scenes are a few hundred MB either way; --compression chooses.
DEFAULT_COMPRESSION = "none"


@dataclass(frozen=True)
class GroundRule:
    """How ground points are found, and whether they are dropped or only marked (``ground`` mask)."""

    plane_height: float | None = None       # None: the published height rule
    y_threshold: float = ground.PUBLISHED_GROUND_Y
    keep: bool = False

    def describe(self) -> str:
        rule = (f"height < {self.plane_height:g} m above the fitted road plane in pc1 and pc2"
                if self.plane_height is not None else f"y < {self.y_threshold:g} m in pc1 and pc2")
        return f"{rule}, {'marked (ground mask)' if self.keep else 'removed'}"

    def mask(self, pc1: np.ndarray, pc2: np.ndarray, seed: int) -> np.ndarray | None:
        if self.plane_height is None:
            return ground.below_height(pc1, pc2, self.y_threshold)
        return ground.near_plane(pc1, pc2, self.plane_height, seed=seed)


@dataclass(frozen=True)
class KittiOptions:
    root: Path
    out: Path
    calib: Path | None = None
    mapping: Path | None = None
    all_scenes: bool = False
    ground: GroundRule = GroundRule()
    max_depth: float = MAX_DEPTH_M
    baseline: float = PUBLISHED_BASELINE_M
    workers: int = 1          # <= 1: compute in the main process
    overwrite: bool = False
    compression: str = DEFAULT_COMPRESSION

    def file_attrs(self, selection: Selection) -> dict:
        """Settings recorded in the file; a resume with different ones is refused by the writer."""
        attrs = {"source_root": str(Path(self.root).resolve()), "ground_rule": self.ground.describe(),
                 "max_depth": self.max_depth, "baseline": self.baseline,
                 "scene_selection": selection.describe(), "min_inlier_fraction": MIN_INLIER_FRACTION}
        for name in ("calib", "mapping"):  # other calibration or selection files: another data set
            if getattr(self, name) is not None:
                attrs[name] = str(Path(getattr(self, name)).resolve())
        return attrs


@dataclass
class SceneResult:
    summary: SceneSummary
    record: PairRecord | None   # None: nothing to write (summary.skipped says why)


def convert_scene(paths: ScenePaths, options: KittiOptions) -> SceneResult:
    """Read, back-project, fit and filter one scene (pure: no output)."""
    calib = read_calib_cam_to_cam(paths.calib, keys=("P_rect_02", "S_rect_02"))
    camera = RectifiedCamera.from_projection(calib["P_rect_02"], paths.calib)
    disp0, valid0 = read_kitti_disparity(paths.disp0)
    size = disp0.shape
    if rectified_image_size(paths.calib, calib["S_rect_02"]) != size:
        raise DataFormatError(paths.calib, f"S_rect_02 = {calib['S_rect_02'][0]:g} {calib['S_rect_02'][1]:g} "
                                           f"(W H), but {paths.disp0.name} is {size[1]}x{size[0]}")
    disp1, valid1 = read_kitti_disparity(paths.disp1, expected_shape=size)
    flow, flow_valid = read_kitti_flow(paths.flow, expected_shape=size)
    objects = read_obj_map(paths.obj_map, expected_shape=size)

    points = scene_points(disp0, valid0, disp1, valid1, flow, flow_valid, camera,
                          baseline=options.baseline, max_depth=options.max_depth)
    name = scene_id(paths.index)
    summary = SceneSummary(name, valid_pixels=points.valid_pixels, points_before_ground=len(points.pc1))
    static = objects.reshape(-1)[points.pixels] == 0
    pc2 = points.pc2

    pose, attrs = _fit_pose(select_rows(points.pc1, static), select_rows(pc2, static), summary, seed=paths.index)
    ground_mask = options.ground.mask(points.pc1, pc2, seed=paths.index)
    if ground_mask is None:
        summary.note = "no road plane found: nothing removed"
        ground_mask = np.zeros(len(points.pc1), dtype=bool)
    keep = np.ones_like(ground_mask) if options.ground.keep else ~ground_mask
    summary.points_after_ground = int(keep.sum())
    if summary.points_after_ground == 0:
        summary.skipped = "no points left after the masks"
        return SceneResult(summary, None)
    if options.ground.keep:
        pc1, flow3, masks = points.pc1, points.flow, {"static": static, "ground": ground_mask}
    else:
        kept = np.flatnonzero(keep)
        pc1, flow3, masks = select_rows(points.pc1, kept), select_rows(points.flow, kept), {"static": static[kept]}
    attrs["points_before_ground"] = summary.points_before_ground
    record = PairRecord(name, pc1, flow3, source=name, proj=calib["P_rect_02"],
                        image_size=size, pose=pose, masks=masks, attrs=attrs)
    return SceneResult(summary, record)


def _fit_pose(p1: np.ndarray, p2: np.ndarray, summary: SceneSummary, seed: int) -> tuple[np.ndarray | None, dict]:
    """The ego-motion from the static points, or None (and why) when it cannot be trusted."""
    summary.static_points = len(p1)
    if len(p1) < MIN_STATIC_POINTS:
        summary.pose_problem = f"only {len(p1)} static points (< {MIN_STATIC_POINTS})"
        return None, {"pose_static_points": len(p1)}
    fit = robust_rigid_fit(p1, p2, seed=seed)
    summary.set_fit(fit.pose, fit.inlier_fraction, fit.rms_m)
    attrs = {"pose_inlier_fraction": fit.inlier_fraction, "pose_rms_m": fit.rms_m,
             "pose_threshold_m": fit.threshold_m, "pose_static_points": len(p1)}
    if fit.inlier_fraction < MIN_INLIER_FRACTION:
        summary.pose_problem = f"inlier fraction {fit.inlier_fraction:.2f} < {MIN_INLIER_FRACTION}"
        return None, attrs
    return fit.pose, attrs


# --- running many scenes ------------------------------------------------------------------------

_worker_options: KittiOptions | None = None


def _init_worker(options: KittiOptions) -> None:
    global _worker_options
    _worker_options = options


def _convert(paths: ScenePaths) -> SceneResult:
    return convert_scene(paths, _worker_options)


def _results(tasks: list[ScenePaths], options: KittiOptions) -> Iterator[SceneResult]:
    """Results in task order, computed here or by a pool of worker processes; a scene's bad input
    raises its DataFormatError here (it pickles across from the worker)."""
    if options.workers <= 1 or len(tasks) <= 1:
        _init_worker(options)
        yield from map(_convert, tasks)
        return
    # fork where available: workers start in milliseconds and inherit the imports.
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else None
    context = multiprocessing.get_context(method)
    with context.Pool(min(options.workers, len(tasks)), initializer=_init_worker, initargs=(options,)) as pool:
        yield from pool.imap(_convert, tasks, chunksize=1)


def plan_scenes(options: KittiOptions) -> tuple[Selection, list[ScenePaths]]:
    """The selected scenes and their files, after checking every file exists and every calibration
    file holds P_rect_02 and S_rect_02 (so a missing input is found before anything is written)."""
    training = training_dir(options.root)
    calib_dir = find_calib_dir(options.root, options.calib)
    selection = select_scenes(discover_scenes(training), options.mapping, options.all_scenes)
    tasks = [ScenePaths.of(training, calib_dir, index) for index in selection.selected]
    for paths in tasks:
        missing = paths.first_missing()
        if missing is not None:
            raise DataFormatError(missing, f"file not found (needed for scene {scene_id(paths.index)})")
        RectifiedCamera.from_projection(read_calib_cam_to_cam(paths.calib)["P_rect_02"], paths.calib)
    return selection, tasks


def convert_kitti(
    options: KittiOptions, *, created_by: str,
    on_start: Callable[[KittiReport, int], None] | None = None,
    on_scene: Callable[[KittiReport], None] | None = None,
    notice: Callable[[str], None] | None = None,
) -> KittiReport:
    """Convert the selected scenes into ``options.out/training.h5``; bad input raises DataFormatError.

    ``on_start(report, scenes_to_compute)`` and ``on_scene(report)`` drive a progress display.
    """
    started = time.perf_counter()
    selection, tasks = plan_scenes(options)
    path = Path(options.out) / f"{SPLIT}.h5"
    report = KittiReport(path, selection, ground_rule=options.ground.describe())
    attrs = options.file_attrs(selection)
    with OutputSet({path: file_attributes(dataset=DATASET, split=SPLIT, **attrs)}, overwrite=options.overwrite,
                   resume_finished=False, notice=notice):
        with PairWriter(path, dataset=DATASET, split=SPLIT, created_by=created_by, overwrite=options.overwrite,
                        compression=parse_compression(options.compression), **attrs) as writer:
            todo = [t for t in tasks if scene_id(t.index) not in writer]
            report.resumed = len(tasks) - len(todo)
            if on_start:
                on_start(report, len(todo))
            for scene in _results(todo, options):
                if scene.record is not None:
                    writer.write(scene.record)
                report.add(scene.summary)
                if on_scene:
                    on_scene(report)
            report.bytes_written = writer.bytes_written
    report.seconds = time.perf_counter() - started
    return report
