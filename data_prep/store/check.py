"""check_store: everything `egoflow prep check` verifies in a pair file, collected as a report."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from egoflow.data_prep.rigid import rotation_angle_and_translation
from egoflow.data_prep.store.reader import open_hdf5
from egoflow.data_prep.store.schema import (
    FILE_ATTRS,
    FRAME,
    INCOMPLETE_GROUP,
    KNOWN_DATASETS,
    OPTIONAL_DATASETS,
    PAIRS_GROUP,
    REQUIRED_DATASETS,
    CAMERA_PAIR_ATTRS,
    REQUIRED_PAIR_ATTRS,
    SCHEMA,
    SCHEMA_VERSION,
    array_problems,
    attr_value,
)


@dataclass
class Stats:
    """min / median / max of one quantity over the pairs that have it."""

    count: int = 0
    min: float = float("nan")
    median: float = float("nan")
    max: float = float("nan")

    @classmethod
    def of(cls, values: list[float]) -> Stats:
        if not values:
            return cls()
        v = np.asarray(values, dtype=np.float64)
        return cls(len(v), float(v.min()), float(np.median(v)), float(v.max()))


@dataclass
class Quantiles:
    """min / 10% / median / 90% / max of one quantity over the pairs that have it."""

    LEVELS = (0.0, 0.1, 0.5, 0.9, 1.0)

    count: int = 0
    values: tuple[float, ...] = ()

    @classmethod
    def of(cls, values: list[float]) -> Quantiles:
        if not values:
            return cls()
        return cls(len(values), tuple(float(q) for q in np.quantile(np.asarray(values, np.float64), cls.LEVELS)))


@dataclass
class CheckReport:
    path: Path
    attrs: dict = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    pairs: int = 0
    points: Stats = field(default_factory=Stats)               # N of pc1 per pair
    pc2_points: Stats = field(default_factory=Stats)           # M of the pairs that store pc2
    rotation_deg: Stats = field(default_factory=Stats)         # pose rotation angle, pairs with a pose
    translation: Stats = field(default_factory=Stats)          # |t| of the pose (metres / scene units)
    masks: dict[str, int] = field(default_factory=dict)        # mask name -> pairs that carry it
    static_share: Quantiles = field(default_factory=Quantiles)  # share of pc1 in the 'static' mask, per pair

    @property
    def ok(self) -> bool:
        return not self.problems


def check_store(path: str | os.PathLike, *, on_pair: Callable[[int, int], None] | None = None) -> CheckReport:
    """Validate a schema-v1 file. Raises `DataFormatError` only when it cannot be opened at all;
    every other defect becomes a line in ``report.problems``. ``on_pair(done, total)`` reports progress."""
    path = Path(path)
    f = open_hdf5(path)
    report = CheckReport(path)
    with f:
        report.attrs = {key: attr_value(value) for key, value in f.attrs.items()}
        report.problems += _file_problems(report.attrs)
        if report.attrs.get("schema") != SCHEMA or report.attrs.get("schema_version") != SCHEMA_VERSION:
            return report  # an unknown layout: checking its pairs would only add noise
        if INCOMPLETE_GROUP in f:
            report.problems.append(f"/{INCOMPLETE_GROUP} holds half-written pairs (an unfinished writer's file)")
        pairs = f.get(PAIRS_GROUP)
        if not isinstance(pairs, h5py.Group):
            report.problems.append(f"no /{PAIRS_GROUP} group")
            return report
        ids = sorted(pairs.keys())
        if not ids:
            report.problems.append("no pairs")
        points, pc2_points, angles, lengths, shares = [], [], [], [], []
        for done, pair_id in enumerate(ids, 1):
            group = pairs[pair_id]
            if not isinstance(group, h5py.Group):
                report.problems.append(f"pair {pair_id}: /{PAIRS_GROUP}/{pair_id} is not a group")
                continue
            found = _pair_problems(group, report.masks)
            report.problems += [f"pair {pair_id}: {p}" for p in found]
            if isinstance(group.get("pc1"), h5py.Dataset) and group["pc1"].ndim == 2:
                points.append(group["pc1"].shape[0])
            if isinstance(group.get("pc2"), h5py.Dataset) and group["pc2"].ndim == 2:
                pc2_points.append(group["pc2"].shape[0])
            pose = group.get("pose")
            if isinstance(pose, h5py.Dataset) and not any("pose" in p for p in found):
                angle, length = rotation_angle_and_translation(pose[()])
                angles.append(angle)
                lengths.append(length)
            static = group.get("static")
            if (isinstance(static, h5py.Dataset) and static.dtype == np.bool_ and static.ndim == 1 and static.size
                    and not any("mask 'static'" in p for p in found)):
                shares.append(float(np.count_nonzero(static[()]) / static.size))
            if on_pair is not None:
                on_pair(done, len(ids))
        report.pairs = len(ids)
        report.points, report.pc2_points = Stats.of(points), Stats.of(pc2_points)
        report.rotation_deg, report.translation = Stats.of(angles), Stats.of(lengths)
        report.static_share = Quantiles.of(shares)
    return report


def _file_problems(attrs: dict) -> list[str]:
    problems = [f"file attribute {name!r} is missing" for name in FILE_ATTRS if name not in attrs]
    expected = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "frame": FRAME}
    problems += [f"file attribute {name!r} is {attrs[name]!r}, expected {value!r}"
                 for name, value in expected.items() if name in attrs and attrs[name] != value]
    if "dataset" in attrs and attrs["dataset"] not in KNOWN_DATASETS:
        problems.append(f"file attribute 'dataset' is {attrs['dataset']!r}, expected one of {KNOWN_DATASETS}")
    problems += [f"file attribute {name!r} is not a non-empty string" for name in ("split", "created_by")
                 if name in attrs and not (isinstance(attrs[name], str) and attrs[name])]
    return problems


def _pair_problems(group: h5py.Group, mask_counts: dict[str, int]) -> list[str]:
    problems = [f"dataset {name!r} is missing" for name in REQUIRED_DATASETS
                if not isinstance(group.get(name), h5py.Dataset)]
    problems += [f"attribute {name!r} is missing" for name in REQUIRED_PAIR_ATTRS if name not in group.attrs]
    read = lambda name: _array(group[name], problems) if name in group else None  # noqa: E731
    pc1 = read("pc1") if isinstance(group.get("pc1"), h5py.Dataset) else None
    # a group named "flow" counts as no flow, so a pair without pc2 is also told that it lacks it
    flow = read("flow") if isinstance(group.get("flow"), h5py.Dataset) else None
    masks = {}
    for name in group:
        if name not in REQUIRED_DATASETS + OPTIONAL_DATASETS:
            mask_counts[name] = mask_counts.get(name, 0) + 1
            masks[name] = read(name)
    attr = lambda name: np.asarray(group.attrs[name]) if name in group.attrs else None  # noqa: E731
    problems += array_problems(pc1, flow, read("pc2"), read("pose"), attr("proj"), attr("image_size"), masks)
    # the camera is optional, but a pair stores both of its attributes or neither
    problems += [f"attribute {name!r} is missing" for name in CAMERA_PAIR_ATTRS
                 if name not in group.attrs and any(other in group.attrs for other in CAMERA_PAIR_ATTRS)]
    if "source" in group.attrs:
        source = attr_value(group.attrs["source"])
        if not (isinstance(source, str) and source):
            problems.append(f"attribute 'source' is {source!r}, expected a non-empty string")
    return problems


def _array(node, problems: list[str]) -> np.ndarray:
    """A dataset's values as an array. A group where a dataset belongs, or data that cannot be decoded
    (e.g. a filter this HDF5 lacks), reads as an empty object array, which fails every dtype check."""
    if isinstance(node, h5py.Dataset):
        try:
            return np.asarray(node[()])
        except OSError as exc:
            problems.append(f"cannot read {node.name} ({exc})")
    return np.empty((0,), dtype=object)
