"""Where HPLFlowNet's preprocessed folders keep their pairs, and how many the full sets have.

FlyingThings3D_subset_processed_35m: ``ROOT/train/<7 digits>/`` and ``ROOT/val/<7 digits>/``;
KITTI_processed_occ_final: ``ROOT/<6 digits>/`` (the scene index). Each pair folder holds
``pc1.npy`` and ``pc2.npy``, and in the paper's pose variant of FlyingThings3D ``Rt_rel.npy``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from egoflow.data_prep.errors import DataFormatError

DATASETS = ("flyingthings3d", "kitti")
FT3D_SPLITS = ("train", "val")
KITTI_SPLIT = "training"
# Folders of the published full sets (a partial copy converts what it has and says so).
FULL_COUNTS = {("flyingthings3d", "train"): 19640, ("flyingthings3d", "val"): 3824, ("kitti", KITTI_SPLIT): 200}
_DIGITS = {"flyingthings3d": 7, "kitti": 6}
PC1, PC2, RT_REL = "pc1.npy", "pc2.npy", "Rt_rel.npy"


@dataclass(frozen=True)
class PairFolder:
    pair_id: str    # the folder name
    path: Path
    source: str     # the folder relative to ROOT, e.g. "train/0000123"

    @property
    def pc1(self) -> Path:
        return self.path / PC1

    @property
    def pc2(self) -> Path:
        return self.path / PC2

    @property
    def rt_rel(self) -> Path:
        return self.path / RT_REL


def pair_folders(root: Path, dataset: str, split: str) -> list[PairFolder]:
    """The pair folders of one split, sorted by name (none where a partial copy lacks the split)."""
    if not Path(root).is_dir():
        raise DataFormatError(root, "not a folder")
    base = Path(root) / split if dataset == "flyingthings3d" else Path(root)
    if not base.is_dir():
        return []
    pattern = re.compile(rf"^\d{{{_DIGITS[dataset]}}}$")
    prefix = f"{split}/" if dataset == "flyingthings3d" else ""
    folders = sorted(p for p in base.iterdir() if p.is_dir() and pattern.match(p.name))
    return [PairFolder(p.name, p, prefix + p.name) for p in folders]


def expected_layout(dataset: str) -> str:
    if dataset == "flyingthings3d":
        return "ROOT/train/<7 digits>/pc1.npy and ROOT/val/<7 digits>/pc1.npy (FlyingThings3D_subset_processed_35m)"
    return "ROOT/<6-digit scene>/pc1.npy (KITTI_processed_occ_final)"


def splits_of(dataset: str) -> tuple[str, ...]:
    return FT3D_SPLITS if dataset == "flyingthings3d" else (KITTI_SPLIT,)
