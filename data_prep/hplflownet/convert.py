"""HPLFlowNet's preprocessed folders -> schema-v1 pair files (``OUT/train.h5`` + ``OUT/val.h5`` for
FlyingThings3D, ``OUT/training.h5`` for KITTI), pair ids = folder names.

The job is a copy, so reading is what costs: reader threads load the next pairs while the main
thread writes (numpy's file reads release the GIL; no pickling between processes). Files are
written through ``PairWriter`` (``.partial``, then renamed): an interrupted run keeps its finished
pairs and a rerun with the same settings continues. Bad input stops the run with one
``DataFormatError`` naming the file and leaves no file this run created; ``skip_bad`` lists and
skips such pairs instead. Every selected folder is checked to hold pc1.npy and pc2.npy before
anything is written.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from egoflow.data_prep.camera import Intrinsics
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.hplflownet.layout import FULL_COUNTS, PairFolder, expected_layout, pair_folders, splits_of
from egoflow.data_prep.hplflownet.read import Camera, CloudBuffers, KittiRule, flyingthings_record, kitti_record
from egoflow.data_prep.io.calib import read_calib_cam_to_cam, rectified_image_size
from egoflow.data_prep.kitti.layout import find_calib_dir
from egoflow.data_prep.kitti.scenes import KEPT_SCENES
from egoflow.data_prep.kitti.selection import select_scenes
from egoflow.data_prep.store.compression import parse_compression
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter, file_attributes
from egoflow.data_prep.store.output_set import OutputSet

SOURCE_FORMAT = "hplflownet"
# FlyingThings3D's processed clouds come from the subset's 960x540 frames and camera (docs/DATA_SPEC.md §A3).
FT3D_CAMERA = Camera(Intrinsics().proj(), (540, 960))


@dataclass(frozen=True)
class HplOptions:
    root: Path
    dataset: str                      # "flyingthings3d" or "kitti"
    out: Path
    calib: Path | None = None         # KITTI: calib_cam_to_cam folder for proj = P_rect_02
    all_scenes: bool = False          # KITTI: all 200 scenes, not the 142 with raw data
    keep_ground: bool = False         # KITTI: store a `ground` mask instead of removing the points
    workers: int = 1                  # reader threads (0: read in the main thread)
    limit: int | None = None          # first N pairs of each split
    skip_bad: bool = False
    overwrite: bool = False
    compression: str = "none"

    def file_attrs(self, selection: str) -> dict:
        """Settings recorded in the file; a resume with different ones is refused by the writer."""
        # the source's folder is part of the data set's identity (two copies are two data sets to a resume);
        # --limit is not: a rerun that goes on past an earlier --limit continues the same file
        attrs = {"source_format": SOURCE_FORMAT, "source_root": str(Path(self.root).resolve()),
                 "selection": selection}
        if self.dataset == "kitti":
            rule = KittiRule(keep_ground=self.keep_ground)
            attrs |= {"ground_rule": f"y < {rule.ground_y:g} m in pc1 and pc2, "
                                     + ("marked (ground mask)" if rule.keep_ground else "removed"),
                      "max_depth": rule.max_depth, "camera": "P_rect_02" if self.calib else "none"}
            if self.calib is not None:
                attrs["calib"] = str(Path(self.calib).resolve())
        return attrs


@dataclass
class SplitPlan:
    split: str
    found: int                                   # pair folders in ROOT
    folders: list[PairFolder]                    # the ones to convert (selection, limit)
    selection: str
    missing: list[str] = field(default_factory=list)   # "<file>: file not found" of skipped folders


@dataclass
class SplitReport:
    split: str
    path: Path
    found: int
    full: int                       # folders of the published full set
    planned: int
    selection: str
    written: int = 0
    resumed: int = 0                # finished by an earlier run
    with_pose: int = 0
    empty: list[str] = field(default_factory=list)     # pair ids with no point left (KITTI rules)
    bad: list[str] = field(default_factory=list)       # "<file>: <problem>" of pairs skipped with skip_bad
    points_in_files: int = 0
    points_written: int = 0
    bytes_read: int = 0
    bytes_written: int = 0
    seconds: float = 0.0

    def coverage(self) -> str:
        part = "the full set" if self.found == self.full else "a partial copy"
        return f"{self.found} of the full set's {self.full} folders found ({part})"


def output_path(out: Path, split: str) -> Path:
    return Path(out) / f"{split}.h5"


def plan_splits(options: HplOptions) -> list[SplitPlan]:
    """Every split's folders after selection and --limit; a folder without pc1.npy or pc2.npy is an
    error here (before anything is written), or listed as skipped with skip_bad."""
    plans, calib = [], calib_dir(options)
    for split in splits_of(options.dataset):
        folders = pair_folders(options.root, options.dataset, split)
        found = len(folders)
        selection = "all folders"  # the rule, not counts: a copy that grows later continues the same file
        if options.dataset == "kitti":
            chosen = select_scenes([int(f.pair_id) for f in folders], all_scenes=options.all_scenes)
            keep = set(chosen.selected)
            folders = [f for f in folders if int(f.pair_id) in keep]
            selection = "all scenes" if options.all_scenes else f"the {len(KEPT_SCENES)} scenes with KITTI raw data"
        plan = SplitPlan(split, found, [], selection)
        if options.limit is not None:
            folders = folders[:options.limit]
        for folder in folders:
            needed = (folder.pc1, folder.pc2) + ((calib / f"{folder.pair_id}.txt",) if calib else ())
            missing = next((p for p in needed if not p.is_file()), None)
            if missing is None:
                plan.folders.append(folder)
            elif options.skip_bad:
                plan.missing.append(str(DataFormatError(missing, "file not found")))
            else:
                raise DataFormatError(missing, "file not found")
        plans.append(plan)
    if not any(plan.found for plan in plans):
        raise DataFormatError(options.root, f"holds no pair folders; expected {expected_layout(options.dataset)}")
    return plans


def calib_dir(options: HplOptions) -> Path | None:
    """KITTI's calib_cam_to_cam folder from --calib (checked to hold .txt files), else None."""
    if options.dataset != "kitti" or options.calib is None:
        return None
    return find_calib_dir(options.root, options.calib)


def _cameras(options: HplOptions) -> Callable[[PairFolder], Camera | None]:
    """Per pair: FlyingThings3D's fixed camera; KITTI's P_rect_02 with --calib, else none."""
    if options.dataset == "flyingthings3d":
        return lambda folder: FT3D_CAMERA
    folder_of_calib = calib_dir(options)
    if folder_of_calib is None:
        return lambda folder: None

    def camera(folder: PairFolder) -> Camera:
        path = folder_of_calib / f"{folder.pair_id}.txt"
        calib = read_calib_cam_to_cam(path, keys=("P_rect_02", "S_rect_02"))
        return Camera(calib["P_rect_02"], rectified_image_size(path, calib["S_rect_02"]))
    return camera


@dataclass
class _Read:
    folder: PairFolder
    record: PairRecord | None = None
    points_in_file: int = 0
    bytes_read: int = 0
    error: DataFormatError | None = None


def _reader(options: HplOptions, buffers: CloudBuffers) -> Callable[[PairFolder], _Read]:
    camera_of = _cameras(options)
    rule = KittiRule(keep_ground=options.keep_ground)

    def read(folder: PairFolder) -> _Read:
        try:
            if options.dataset == "flyingthings3d":
                record = flyingthings_record(folder, camera_of(folder), buffers)
                points = len(record.pc1)
            else:
                record, points = kitti_record(folder, rule, camera_of(folder))
        except DataFormatError as err:
            return _Read(folder, error=err)
        files = (folder.pc1, folder.pc2) + ((folder.rt_rel,) if record is not None and record.pose is not None else ())
        return _Read(folder, record, points, sum(p.stat().st_size for p in files))
    return read


def read_ahead(read: Callable[[PairFolder], _Read], folders: list[PairFolder], workers: int) -> Iterator[_Read]:
    """Results in folder order, with up to 2·workers pairs read ahead by threads (0: read here)."""
    if workers <= 0:
        yield from map(read, folders)
        return
    pool = ThreadPoolExecutor(workers, thread_name_prefix="hpl-read")
    try:
        pending, upcoming = deque(), iter(folders)
        for folder in upcoming:
            pending.append(pool.submit(read, folder))
            if len(pending) >= 2 * workers:
                break
        while pending:
            result = pending.popleft().result()
            following = next(upcoming, None)
            if following is not None:
                pending.append(pool.submit(read, following))
            yield result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _convert_split(plan: SplitPlan, options: HplOptions, created_by: str, report: SplitReport,
                   on_start, on_pair) -> None:
    with PairWriter(report.path, dataset=options.dataset, split=plan.split, created_by=created_by,
                    overwrite=options.overwrite, compression=parse_compression(options.compression),
                    **options.file_attrs(plan.selection)) as writer:
        todo = [f for f in plan.folders if f.pair_id not in writer]
        report.resumed = len(plan.folders) - len(todo)
        if on_start:
            on_start(report, len(todo))
        buffers = CloudBuffers()
        for result in read_ahead(_reader(options, buffers), todo, options.workers):
            if result.error is not None:
                if not options.skip_bad:
                    raise result.error
                report.bad.append(str(result.error))
            elif result.record is None:
                report.empty.append(result.folder.pair_id)
            else:
                writer.write(result.record)
                report.written += 1
                report.with_pose += result.record.pose is not None
                report.points_written += len(result.record.pc1)
                buffers.give_back(result.record.pc1, result.record.flow)  # written: the next pair reads into them
            report.points_in_files += result.points_in_file
            report.bytes_read += result.bytes_read
            if on_pair:
                on_pair(report)
        report.bytes_written = writer.bytes_written


def convert_hplflownet(
    options: HplOptions, *, created_by: str,
    on_start: Callable[[SplitReport, int], None] | None = None,
    on_pair: Callable[[SplitReport], None] | None = None,
    notice: Callable[[str], None] | None = None,
) -> list[SplitReport]:
    """Convert every split; ``on_start(report, pairs_to_read)`` and ``on_pair(report)`` drive a
    progress display. The splits are one :class:`OutputSet`: bad input raises DataFormatError (unless
    ``skip_bad``) after removing every file this run started afresh and putting back the files
    ``overwrite`` was to replace; Ctrl-C raises :class:`OutputInterrupted`."""
    if Path(options.out).exists() and not Path(options.out).is_dir():
        raise DataFormatError(options.out, "exists and is not a folder (--out takes a folder)")
    plans = plan_splits(options)
    found = [plan for plan in plans if plan.found]  # a partial copy without a split leaves its file alone
    outputs = OutputSet({output_path(options.out, plan.split): file_attributes(
        dataset=options.dataset, split=plan.split, **options.file_attrs(plan.selection)) for plan in found},
        overwrite=options.overwrite, notice=notice)
    reports = []
    with outputs:
        for plan in plans:
            path = output_path(options.out, plan.split)
            report = SplitReport(plan.split, path, plan.found, FULL_COUNTS[(options.dataset, plan.split)],
                                 len(plan.folders) + len(plan.missing), plan.selection, bad=list(plan.missing))
            if plan.found:
                started = time.perf_counter()
                _convert_split(plan, options, created_by, report, on_start, on_pair)
                report.seconds = time.perf_counter() - started
            reports.append(report)
    return reports
