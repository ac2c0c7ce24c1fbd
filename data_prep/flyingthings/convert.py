"""The converter: worker processes read and back-project pairs, the main process writes them.

One output file per split (``OUT/train.h5``, ``OUT/val.h5``; with ``--shard K/N``
``OUT/train.shard-K-of-N.h5``). The file is written through ``<name>.partial`` by
:class:`egoflow.data_prep.store.writer.PairWriter`: an interrupted run leaves the partial file with its finished
pairs, and a rerun with the same settings continues where it stopped. Results are written in
subset order whatever the number of workers, so every run produces the same content.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.camera import Intrinsics
from egoflow.data_prep.flyingthings.merge import open_shards
from egoflow.data_prep.flyingthings.pool import Computed, computed_pairs
from egoflow.data_prep.flyingthings.plan import PairTask, SplitPlan
from egoflow.data_prep.store.compression import parse_compression
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter, partial_path

DATASET = "flyingthings3d"
# The main process compresses what the workers compute, so the codec bounds the throughput. Measured
# on 960x540 pairs (`egoflow bench prep_flyingthings`): uncompressed costs ~33 ms CPU per pair in
# all and stores 24 bytes per point, the reference's size for the same points; lzf+shuffle saves
# 35 % of the bytes for ~2.6x the CPU, gzip4+shuffle 50 % for ~6x. The preset or --compression chooses.
DEFAULT_COMPRESSION = "none"


@dataclass(frozen=True)
class ConvertSettings:
    camera: Intrinsics = Intrinsics()
    max_depth: float = MAX_DEPTH_M
    pairing: str = "exact"
    require_pose: bool = True
    workers: int = 1          # 0: compute in the main process
    skip_bad: bool = False
    overwrite: bool = False
    shard: tuple[int, int] | None = None
    compression: str = DEFAULT_COMPRESSION

    def file_attrs(self) -> dict:
        """Settings recorded in the file; a resume with different ones is refused by the writer."""
        attrs = {
            "focal": self.camera.focal, "cx": self.camera.cx, "cy": self.camera.cy,
            "baseline": self.camera.baseline, "max_depth": self.max_depth, "pose_pairing": self.pairing,
            "require_pose": int(self.require_pose),
        }
        if self.shard is not None:
            attrs["shard"] = f"{self.shard[0]}/{self.shard[1]}"
        return attrs


@dataclass
class SplitReport:
    split: str
    path: Path
    candidates: int = 0              # pairs in the split (into_future files)
    planned: int = 0                 # after shard and limit
    written: int = 0
    resumed: int = 0                 # finished by an earlier run
    merged: int = 0                  # copied from shard files
    skipped: Counter = field(default_factory=Counter)  # reason -> pairs
    bad: list[str] = field(default_factory=list)       # "<file>: <problem>" of pairs skipped with --skip-bad
    points: list[int] = field(default_factory=list)    # per written pair
    pixel_counts: Counter = field(default_factory=Counter)  # occluded, non_finite, beyond_depth, kept
    non_finite_pairs: int = 0        # written pairs that had non-finite pixels dropped
    bytes_written: int = 0
    seconds: float = 0.0


def source_attrs(subset_root: Path, camera_data: Path, unused_files: Path) -> dict:
    """The inputs as file attributes: a resume from another copy of the data set is another data set."""
    return {"source_root": str(Path(subset_root).resolve()), "camera_data": str(Path(camera_data).resolve()),
            "unused_files": str(Path(unused_files).resolve())}


def output_path(out_dir: Path, split: str, shard: tuple[int, int] | None) -> Path:
    name = split if shard is None else f"{split}.shard-{shard[0]}-of-{shard[1]}"
    return Path(out_dir) / f"{name}.h5"


# --- main side --------------------------------------------------------------------------------

def convert_split(
    plan: SplitPlan,
    out_dir: Path,
    settings: ConvertSettings,
    *,
    created_by: str,
    shards: list[Path] = (),
    on_pair: Callable[[SplitReport], None] | None = None,
    on_start: Callable[[SplitReport, int], None] | None = None,
    source: dict | None = None,
) -> SplitReport:
    """Write one split's planned pairs; ``source``: file attributes naming the inputs. Pairs held by the finished ``shards`` files are copied from
    them. ``on_start(report, pairs_to_compute)`` and ``on_pair(report)`` (after each computed pair)
    drive a progress display. Bad input raises DataFormatError (or is skipped with ``skip_bad``)."""
    path = output_path(out_dir, plan.split, settings.shard)
    report = SplitReport(plan.split, path, plan.candidates, len(plan.tasks) + sum(plan.skipped.values()))
    report.skipped.update(plan.skipped)
    if path.exists() and not settings.overwrite:
        raise DataFormatError(path, "output file exists; pass --overwrite to replace it")
    started = time.perf_counter()
    fresh = settings.overwrite or not partial_path(path).exists()
    proj = settings.camera.proj()
    file_attrs = {**settings.file_attrs(), **(source or {})}
    attrs = {"dataset": DATASET, "split": plan.split, **file_attrs}
    stores = open_shards(list(shards), attrs)
    try:
        with PairWriter(path, dataset=DATASET, split=plan.split, created_by=created_by,
                        overwrite=settings.overwrite, compression=parse_compression(settings.compression),
                        **file_attrs) as writer:
            todo = [t for t in plan.tasks if t.pair_id not in writer]
            report.resumed = len(plan.tasks) - len(todo)
            todo = _copy_from_shards(report, writer, todo, stores)
            if on_start:
                on_start(report, len(todo))
            results = computed_pairs(plan.split_dir, settings.camera, settings.max_depth,
                                     [t.index for t in todo], settings.workers)
            try:
                for task, result in zip(todo, results):
                    try:
                        _record(report, writer, task, result, proj, settings)
                    finally:
                        result.release()
                    if on_pair:
                        on_pair(report)
            finally:
                results.close()  # stops the worker pool now, also on an error or Ctrl-C
            report.bytes_written = writer.bytes_written
    except DataFormatError:
        # Bad input: a run that started afresh leaves nothing behind; a resumed run keeps the
        # earlier run's finished pairs in the partial file.
        if fresh:
            partial_path(path).unlink(missing_ok=True)
        raise
    finally:
        for store in stores:
            store.close()
    report.seconds = time.perf_counter() - started
    return report


def _copy_from_shards(report: SplitReport, writer: PairWriter, todo: list[PairTask],
                      stores: list) -> list[PairTask]:
    """Copy the pairs the shards hold; the rest are left to compute."""
    left = []
    for task in todo:
        store = next((s for s in stores if task.pair_id in s), None)
        if store is None:
            left.append(task)
            continue
        record = store[task.pair_id]
        writer.write(record)
        report.written += 1
        report.merged += 1
        report.points.append(len(record.pc1))
        report.non_finite_pairs += int(record.attrs.get("non_finite_pixels", 0)) > 0
    return left


def _record(report: SplitReport, writer: PairWriter, task: PairTask, result: Computed,
            proj: np.ndarray, settings: ConvertSettings) -> None:
    if result.error is not None:
        if not settings.skip_bad:
            raise result.error
        report.skipped["bad input"] += 1
        report.bad.append(f"{task.pair_id}: {result.error}")
        return
    cloud = result.cloud
    counts = cloud.counts
    report.pixel_counts.update({k: v for k, v in counts.items() if k != "pixels"})
    if len(cloud.pc1) == 0:
        report.skipped["empty after masks"] += 1
        return
    attrs = {"pose_from": task.pose_from, "non_finite_pixels": counts["non_finite"]}
    writer.write(PairRecord(task.pair_id, cloud.pc1, cloud.flow, task.source, proj, cloud.image_size,
                            pose=task.pose, attrs=attrs))
    report.written += 1
    report.points.append(len(cloud.pc1))
    report.non_finite_pairs += counts["non_finite"] > 0
