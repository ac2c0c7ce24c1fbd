"""What `egoflow prep synthetic` does, without the command line: HDF5 pairs or a raw tree into OUT.

Refusals are ``DataFormatError`` lines naming OUT. A raw tree is rendered into ``OUT.partial`` and
renamed when complete, and an existing OUT is replaced only when asked and only if it holds nothing
but a synthetic tree of that format.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.store.reader import open_pair_file
from egoflow.data_prep.synthetic.flyingthings_tree import FlyingThingsTruth, render_flyingthings_tree
from egoflow.data_prep.synthetic.kitti_tree import KittiTruth, render_kitti_tree
from egoflow.data_prep.synthetic.pairs import write_synthetic_pairs
from egoflow.data_prep.synthetic.scenes import scene_layout

DEFAULT_PAIRS = 256
DEFAULT_KITTI_SCENES = 3
FT3D_FIXTURE_PAIRS = 11  # into_future pairs of the §D2 fixture scenes (train 9 + val 2)
FT3D_PAIRS_PER_SCENE = 9  # an extra scene has frames 6-15
TREE_ENTRIES = {"flyingthings": {"subset", "camera_data", "all_unused_files.txt"},
                "kitti": {"data_scene_flow", "data_scene_flow_calib", "devkit"}}


@dataclass(frozen=True)
class PairFileSummary:
    path: Path
    pairs: int
    points: tuple[int, int, int] | None  # min / median / max of pc1 rows; None for an empty file
    static_share: float | None  # share of all points in the 'static' mask
    megabytes: float


def prepare_pairs(out: Path, *, pairs: int = DEFAULT_PAIRS, seed: int = 0, scenes: str = "street",
                  size: str = "small", points: int | None = None, val_fraction: float = 0.2,
                  overwrite: bool = False, created_by: str, progress=None, notice=None) -> list[PairFileSummary]:
    """``write_synthetic_pairs`` into ``out``, then a summary of each file written."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DataFormatError(out, "exists and is not a directory")
    paths = write_synthetic_pairs(out, pairs=pairs, seed=seed, scenes=scenes, val_fraction=val_fraction,
                                  points=points, size=size, overwrite=overwrite, created_by=created_by,
                                  progress=progress, notice=notice)
    return [_summary(path) for path in paths]


def _summary(path: Path) -> PairFileSummary:
    with open_pair_file(path) as f:
        groups = [f["pairs"][pair_id] for pair_id in f["pairs"]]
        counts = np.array([g["pc1"].shape[0] for g in groups])
        static = sum(int(np.count_nonzero(g["static"][()])) for g in groups)
    if not counts.size:
        return PairFileSummary(path, 0, None, None, path.stat().st_size / 1e6)
    return PairFileSummary(path, int(counts.size), (int(counts.min()), int(np.median(counts)), int(counts.max())),
                           static / int(counts.sum()), path.stat().st_size / 1e6)


def prepare_tree(out: Path, raw: str, *, pairs: int | None = None, seed: int = 0, scenes: str = "street",
                 size: str = "small", overwrite: bool = False,
                 progress: Callable[[int, int], None] | None = None) -> FlyingThingsTruth | KittiTruth:
    """A raw ``flyingthings`` tree (at least ``pairs`` into_future pairs: extra scenes beyond the
    fixture's) or ``kitti`` tree (``pairs`` scenes) of ``scenes`` scenes into ``out``."""
    out = Path(out)
    if raw not in TREE_ENTRIES:
        raise ValueError(f"raw must be one of {', '.join(TREE_ENTRIES)}, got {raw!r}")
    scene_layout(scenes)
    if raw == "kitti" and scenes != "street":
        raise DataFormatError(None, f"--scenes {scenes} has no KITTI tree: --raw kitti renders road scenes only")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            raise DataFormatError(out, "exists and is not empty; pass --overwrite to replace it")
        strangers = sorted({p.name for p in out.iterdir()} - TREE_ENTRIES[raw]) if out.is_dir() else [out.name]
        if strangers:
            raise DataFormatError(out, f"holds {', '.join(strangers[:3])}, which a synthetic {raw} tree does not; "
                                       "refusing to replace it, choose another OUT")
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)  # an interrupted earlier render: trees are deterministic, start over
    try:
        if raw == "flyingthings":
            extra = max(0, math.ceil(((pairs or 0) - FT3D_FIXTURE_PAIRS) / FT3D_PAIRS_PER_SCENE))
            extra_val = extra // 5
            truth = render_flyingthings_tree(partial, seed=seed, size=size, extra_train_scenes=extra - extra_val,
                                             extra_val_scenes=extra_val, scenes=scenes, progress=progress)
        else:
            truth = render_kitti_tree(partial, seed=seed, num_scenes=pairs or DEFAULT_KITTI_SCENES, size=size,
                                      progress=progress)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    partial.rename(out)
    truth.root = out
    return truth
