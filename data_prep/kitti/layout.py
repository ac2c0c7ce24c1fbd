"""Where a KITTI Scene Flow 2015 training tree keeps each scene's files, and which scenes it has."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.kitti.scenes import scene_id

CALIB_SUBDIR = Path("data_scene_flow_calib") / "training" / "calib_cam_to_cam"
_SCENE_FILE = re.compile(r"^(\d{6})_10\.png$")


@dataclass(frozen=True)
class ScenePaths:
    """The five files one scene needs (disparities, flow and obj_map are ``<scene>_10.png``)."""

    index: int
    disp0: Path
    disp1: Path
    flow: Path
    obj_map: Path
    calib: Path

    @classmethod
    def of(cls, training: Path, calib_dir: Path, index: int) -> ScenePaths:
        name = f"{scene_id(index)}_10.png"
        return cls(index, training / "disp_occ_0" / name, training / "disp_occ_1" / name,
                   training / "flow_occ" / name, training / "obj_map" / name,
                   calib_dir / f"{scene_id(index)}.txt")

    def all(self) -> tuple[Path, ...]:
        return self.disp0, self.disp1, self.flow, self.obj_map, self.calib

    def first_missing(self) -> Path | None:
        return next((path for path in self.all() if not path.is_file()), None)


def training_dir(root: Path) -> Path:
    """KITTI_ROOT/training, checked to exist (KITTI_ROOT is the data_scene_flow folder)."""
    training = Path(root) / "training"
    if not (training / "disp_occ_0").is_dir():
        raise DataFormatError(training / "disp_occ_0",
                              "not found; KITTI_ROOT must be the data_scene_flow folder (with training/disp_occ_0)")
    return training


def discover_scenes(training: Path) -> list[int]:
    """Scene indices with a ``disp_occ_0/<scene>_10.png``, sorted."""
    found = sorted(int(m.group(1)) for p in (training / "disp_occ_0").iterdir()
                   if (m := _SCENE_FILE.match(p.name)))
    if not found:
        raise DataFormatError(training / "disp_occ_0", "holds no <scene>_10.png files")
    return found


def find_calib_dir(root: Path, calib: Path | None) -> Path:
    """The calib_cam_to_cam folder: from --calib (that folder, or a data_scene_flow_calib root), else
    beside KITTI_ROOT (the two archives unpacked into one folder) or inside its training folder."""
    if calib is not None:
        candidates = [Path(calib), Path(calib) / "training" / "calib_cam_to_cam", Path(calib) / "calib_cam_to_cam"]
    else:
        root = Path(root)
        candidates = [root.parent / CALIB_SUBDIR, root / "training" / "calib_cam_to_cam"]
    for candidate in candidates:
        if candidate.is_dir() and any(candidate.glob("*.txt")):
            return candidate
    looked = ", ".join(str(c) for c in candidates)
    hint = "" if calib is not None else "; pass --calib"
    raise DataFormatError(None, f"no calib_cam_to_cam folder with .txt files found (looked in {looked}){hint}")
