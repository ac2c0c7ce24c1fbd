"""What one split's conversion will do, decided in the main process before any output exists.

Index ranking, the check against the subset's files, every pair's pose (camera data is small and read
once), which pairs are skipped for lack of a pose, the shard and the limit. Every input problem that
can be found without decoding the pixel files is raised here, so it leaves no output behind.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.flyingthings.index import (
    FRAME_FILES,
    FUTURE_FILES,
    FrameRef,
    SubsetIndex,
    build_subset_index,
    check_against_subset,
    subset_file,
    subset_future_indices,
)
from egoflow.data_prep.flyingthings.poses import relative_pose_hpl
from egoflow.data_prep.io.unused_files import UnusedEntry

PAIRINGS = ("exact", "paper")


@dataclass(frozen=True)
class PairTask:
    index: int               # subset index
    source: str              # "TRAIN/A/0000 frame 6->7": the frames of the point clouds
    pose: np.ndarray | None  # (4, 4) HPL-frame relative pose, None when --no-require-pose and missing
    pose_from: str           # the camera_data frames the pose was computed from

    @property
    def pair_id(self) -> str:
        return f"{self.index:07d}"


@dataclass
class SplitPlan:
    split: str
    split_dir: Path
    index: SubsetIndex
    candidates: int                  # pairs of the split (into_future files), before shard and limit
    tasks: list[PairTask]
    skipped: Counter = field(default_factory=Counter)  # reason -> pairs (within shard and limit)


def pose_frames(index: SubsetIndex, i: int, pairing: str) -> tuple[FrameRef, FrameRef | None]:
    """The frames whose cameras give pair i's pose: (frame, frame + 1) exactly, or the reference's
    (entry i, entry i + 1) of the subset order (docs/DATA_SPEC.md §B4: wrong across a scene boundary)."""
    ref = index.frames[i]
    if pairing == "exact":
        return ref, FrameRef(ref.scene, ref.frame + 1)
    return ref, index.frames[i + 1] if i + 1 < len(index) else None


def shard_slice(count: int, shard: tuple[int, int] | None) -> slice:
    """Shard k of n (1-based) gets the k-th of n contiguous, near-equal blocks of the pairs."""
    if shard is None:
        return slice(0, count)
    k, n = shard
    return slice((k - 1) * count // n, k * count // n)


def plan_split(
    subset_root: Path,
    camera_root: Path,
    unused: list[UnusedEntry],
    split: str,
    *,
    pairing: str = "exact",
    require_pose: bool = True,
    shard: tuple[int, int] | None = None,
    limit: int | None = None,
) -> SplitPlan:
    if pairing not in PAIRINGS:
        raise ValueError(f"pose pairing must be one of {PAIRINGS}, got {pairing!r}")
    split_dir = Path(subset_root) / split
    if not split_dir.is_dir():
        raise DataFormatError(split_dir, "directory not found (expected the subset's train/ and val/)")
    count, future = subset_future_indices(split_dir)
    index = build_subset_index(Path(camera_root), unused, split, future)
    pairs = check_against_subset(index, split_dir, count, future)
    chosen = pairs[shard_slice(len(pairs), shard)][: limit]
    _require_files(split_dir, chosen)
    plan = SplitPlan(split, split_dir, index, len(pairs), [])
    for i in chosen:
        ref = index.frames[i]
        first, second = pose_frames(index, i, pairing)
        cam1 = index.camera(first)
        cam2 = index.camera(second) if second is not None else None
        pose_from = f"{first} -> {second}"
        if cam1 is None or cam2 is None:
            if require_pose:
                plan.skipped["no pose"] += 1
                continue
            pose = None
        else:
            pose = relative_pose_hpl(cam1.left, cam2.left)
        plan.tasks.append(PairTask(i, f"{ref.scene} frame {ref.frame}->{ref.frame + 1}", pose, pose_from))
    return plan


def _require_files(split_dir: Path, indices: list[int]) -> None:
    """Every modality file of every chosen pair exists (one listing per directory, no per-file stat)."""
    for pattern in (FRAME_FILES | FUTURE_FILES).values():
        directory = subset_file(split_dir, pattern, 0).parent
        present = set(directory.iterdir()) if directory.is_dir() else set()
        missing = next((i for i in indices if subset_file(split_dir, pattern, i) not in present), None)
        if missing is not None:
            raise DataFormatError(subset_file(split_dir, pattern, missing), "file not found (a needed modality file)")
