"""`egoflow prep flyingthings` as library calls: a dataset preset (camera, depth cut, codec) with the
command line's overrides becomes :class:`ConvertSettings`; :func:`convert_flyingthings` then refuses
existing outputs before any work and plans, converts and optionally pose-checks each split.

Torch-free (the preset is validated by egoflow's torch-free config loader), so `prep` starts quickly.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from pydantic import PositiveFloat, field_validator

from egoflow.base.presets import load_preset, preset_source
from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.base.schema import StrictModel, validate
from egoflow.data_prep.camera import Intrinsics
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.flyingthings.convert import (DATASET, DEFAULT_COMPRESSION, ConvertSettings, SplitReport, output_path,
                                            source_attrs)
from egoflow.data_prep.store.output_set import OutputSet
from egoflow.data_prep.store.writer import file_attributes

# (on_start(report, pairs_to_compute), on_pair(report)): what convert_split calls while it works
Hooks = tuple[Callable, Callable]


class CameraPreset(StrictModel):
    focal: PositiveFloat
    cx: float
    cy: float
    baseline: PositiveFloat = 1.0


class DatasetPreset(StrictModel):
    """``configs/datasets/<name>.yaml``."""

    camera: CameraPreset
    max_depth: PositiveFloat = MAX_DEPTH_M
    compression: str = DEFAULT_COMPRESSION

    @field_validator("compression")
    @classmethod
    def _codec(cls, text: str) -> str:
        from egoflow.data_prep.store.compression import parse_compression

        parse_compression(text)  # its ValueError names the accepted codecs
        return text


def settings_from_preset(preset: str, *, focal: Optional[float] = None, cx: Optional[float] = None,
                         cy: Optional[float] = None, max_depth: Optional[float] = None,
                         compression: Optional[str] = None, **settings) -> ConvertSettings:
    """The preset (a name in configs/datasets or a YAML path) with the given values replacing its own;
    ``settings``: the other :class:`ConvertSettings` fields (pairing, workers, shard, ...)."""
    raw = load_preset("datasets", preset)
    camera = {k: v for k, v in (("focal", focal), ("cx", cx), ("cy", cy)) if v is not None}
    merged = {**raw, "camera": {**(raw.get("camera") or {}), **camera}}
    merged |= {k: v for k, v in (("max_depth", max_depth), ("compression", compression)) if v is not None}
    config = validate(DatasetPreset, merged, preset_source("datasets", preset))
    return ConvertSettings(camera=Intrinsics(**config.camera.model_dump()), max_depth=config.max_depth,
                           compression=config.compression, **settings)


@dataclass
class SplitResult:
    report: SplitReport
    pose_check: object = None  # check_poses.PoseCheck when asked for


def convert_flyingthings(subset_root: Path, camera_data: Path, unused_files: Path, out: Path,
                         splits: list[str], settings: ConvertSettings, *, limit: Optional[int] = None,
                         check_pairs: int = 0, created_by: str = "",
                         progress: Callable[[str], AbstractContextManager[Hooks]] | None = None,
                         notice: Callable[[str], None] | None = None) -> Iterator[SplitResult]:
    """Convert each split in turn, yielding its report (and the pose check of ``check_pairs`` random pairs).

    The splits' files are one :class:`OutputSet`: every output is checked before the first pair is read,
    so a refused run leaves nothing behind; bad input in any split removes the files this run started
    and, with ``overwrite``, puts back the files it was to replace (set aside until every split is
    written); Ctrl-C raises :class:`OutputInterrupted`.
    ``progress(split)``: a context around one split's conversion that gives its :data:`Hooks`.
    """
    from egoflow.data_prep.flyingthings.check_poses import check_poses
    from egoflow.data_prep.flyingthings.convert import convert_split
    from egoflow.data_prep.flyingthings.merge import shard_files
    from egoflow.data_prep.flyingthings.plan import plan_split
    from egoflow.data_prep.io.unused_files import read_unused_files

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DataFormatError(out, "exists and is not a folder (--out takes a folder)")
    source = source_attrs(subset_root, camera_data, unused_files)
    # every split's file is checked (and, with overwrite, set aside) together before the first pair is read
    outputs = OutputSet({output_path(out, split, settings.shard): file_attributes(
        dataset=DATASET, split=split, **settings.file_attrs(), **source) for split in splits},
        overwrite=settings.overwrite, resume_finished=False, notice=notice)
    unused = read_unused_files(unused_files)
    with outputs:
        for split in splits:
            plan = plan_split(subset_root, camera_data, unused, split, pairing=settings.pairing,
                              require_pose=settings.require_pose, shard=settings.shard, limit=limit)
            shards = shard_files(out, split) if settings.shard is None else []
            with (progress(split) if progress else nullcontext((None, None))) as (on_start, on_pair):
                report = convert_split(plan, out, settings, created_by=created_by, shards=shards,
                                       on_start=on_start, on_pair=on_pair, source=source)
            poses = check_poses(report.path, plan.index, settings.pairing, pairs=check_pairs,
                                baseline=settings.camera.baseline) if check_pairs else None
            yield SplitResult(report, poses)
