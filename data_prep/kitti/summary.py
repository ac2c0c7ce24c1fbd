"""What one conversion did, per scene and in total (printed by `egoflow prep kitti`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egoflow.data_prep.kitti.selection import Selection
from egoflow.data_prep.rigid import rotation_angle_and_translation


@dataclass
class SceneSummary:
    scene: str
    valid_pixels: int = 0              # valid disparity at t and t+1 and valid flow
    points_before_ground: int = 0      # after the depth cut
    points_after_ground: int = 0       # stored points (all of them with --keep-ground)
    static_points: int = 0             # obj_map == 0 points the pose was fitted on
    rotation_deg: float = float("nan")
    translation_m: float = float("nan")
    inlier_fraction: float = float("nan")
    rms_m: float = float("nan")
    pose_problem: str = ""             # non-empty: written without `pose`
    skipped: str = ""                  # non-empty: not written at all
    note: str = ""

    def set_fit(self, pose: np.ndarray, inlier_fraction: float, rms_m: float) -> None:
        self.rotation_deg, self.translation_m = rotation_angle_and_translation(pose)
        self.inlier_fraction = inlier_fraction
        self.rms_m = rms_m


@dataclass
class KittiReport:
    path: Path
    selection: Selection
    ground_rule: str = ""
    scenes: list[SceneSummary] = field(default_factory=list)
    resumed: int = 0                   # finished by an earlier run
    bytes_written: int = 0
    seconds: float = 0.0

    def add(self, summary: SceneSummary) -> None:
        self.scenes.append(summary)

    @property
    def written(self) -> list[SceneSummary]:
        return [s for s in self.scenes if not s.skipped]

    @property
    def skipped(self) -> list[SceneSummary]:
        return [s for s in self.scenes if s.skipped]

    @property
    def without_pose(self) -> list[SceneSummary]:
        return [s for s in self.written if s.pose_problem]

    def column(self, name: str, *, with_pose: bool = False) -> np.ndarray:
        """One quantity over the written scenes (only those with a pose when `with_pose`)."""
        rows = [s for s in self.written if not (with_pose and s.pose_problem)]
        return np.array([getattr(s, name) for s in rows], dtype=np.float64)
