"""Subset index <-> full-dataset frame (docs/DATA_SPEC.md §B3).

The subset numbers the frames of a split 0000000, 0000001, … in lexicographic order of
(letter, scene, frame) over the full dataset's frames that are *not* in all_unused_files.txt.
The full dataset's scenes are the directories of the camera data. A block missing from a
camera_data.txt (62 real files lack "Frame 15") means a missing pose, not a missing frame.
"""

from __future__ import annotations

import os
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.camera_data import CameraFrame, read_camera_data
from egoflow.data_prep.io.unused_files import UnusedEntry

# Subset split directory name -> full-dataset split directory name.
FULL_SPLIT = {"train": "TRAIN", "val": "TEST"}
LETTERS = ("A", "B", "C")
# Figures of the real dataset, quoted in messages only; every check uses the data given.
REAL_FRAME_COUNTS = {"train": 21818, "val": 4248}

_SCENE_DIR = re.compile(r"^\d{4}$")
_INDEX_FILE = re.compile(r"^(\d{7})\.")

# The left-view modality files of one subset index; the into_future ones exist only for pairs.
FRAME_FILES = {"disparity": "disparity/left/{i}.pfm", "disparity_occlusions": "disparity_occlusions/left/{i}.png"}
FUTURE_FILES = {
    "disparity_change": "disparity_change/left/into_future/{i}.pfm",
    "flow": "flow/left/into_future/{i}.flo",
    "flow_occlusions": "flow_occlusions/left/into_future/{i}.png",
}


@dataclass(frozen=True, order=True)
class SceneKey:
    split: str   # "TRAIN" | "TEST"
    letter: str  # "A" | "B" | "C"
    number: int

    def __str__(self) -> str:
        return f"{self.split}/{self.letter}/{self.number:04d}"


@dataclass(frozen=True, order=True)
class FrameRef:
    scene: SceneKey
    frame: int

    def __str__(self) -> str:
        return f"{self.scene} frame {self.frame}"


@dataclass
class Scene:
    key: SceneKey
    camera_path: Path
    cameras: dict[int, CameraFrame] | None  # None: camera_data.txt is missing
    frames: range                           # the scene's full-dataset frames


@dataclass
class SubsetIndex:
    """One subset split's frames in subset order, and the scenes they come from."""

    split: str                    # "train" | "val"
    frames: list[FrameRef]        # subset index -> full-dataset frame
    scenes: dict[SceneKey, Scene]

    def __len__(self) -> int:
        return len(self.frames)

    def has_future(self, index: int) -> bool:
        """Whether the subset holds into_future files for this index: every frame but a scene's last."""
        ref = self.frames[index]
        return ref.frame < self.scenes[ref.scene].frames[-1]

    def camera(self, ref: FrameRef) -> CameraFrame | None:
        """The camera_data block of a frame, None if the file lacks it; a missing file is an error."""
        scene = self.scenes[ref.scene]
        if scene.cameras is None:
            raise DataFormatError(scene.camera_path, f"file not found (needed for the pose of {ref})")
        return scene.cameras.get(ref.frame)


def scan_scenes(camera_root: Path, split: str) -> dict[SceneKey, Path]:
    """Scene directories NNNN under camera_root/{TRAIN|TEST}/{A|B|C}, with their camera_data.txt path."""
    full = FULL_SPLIT[split]
    split_dir = camera_root / full
    if not split_dir.is_dir():
        raise DataFormatError(split_dir, "directory not found (expected the camera data's TRAIN/ and TEST/)")
    scenes = {}
    for letter in LETTERS:
        letter_dir = split_dir / letter
        if not letter_dir.is_dir():
            continue
        for name in os.listdir(letter_dir):
            if _SCENE_DIR.match(name) and (letter_dir / name).is_dir():
                scenes[SceneKey(full, letter, int(name))] = letter_dir / name / "camera_data.txt"
    if not scenes:
        raise DataFormatError(split_dir, "no scene directories A|B|C/NNNN found")
    return dict(sorted(scenes.items()))


def regular_span(cameras: list[dict[int, CameraFrame]]) -> range:
    """The most common first..last frame span among the split's camera_data files (6..15 for real
    data): the guess for a scene whose camera_data.txt is missing."""
    spans = Counter((min(c), max(c)) for c in cameras if c)
    if not spans:
        return range(0)
    (first, last), _ = spans.most_common(1)[0]
    return range(first, last + 1)


def build_subset_index(
    camera_root: Path, unused: list[UnusedEntry], split: str, future: set[int] | None = None
) -> SubsetIndex:
    """Rank the split's full-dataset frames that are not unused (either view listed counts as unused).

    A scene spans the frames of its camera blocks and of its unused-list entries, from the split's
    regular first frame on. Where the camera
    file lacks the last blocks (62 real files lack "Frame 15"), the subset itself tells: if the
    scene's last frame holds into_future files (``future``: subset indices that have them), the scene
    goes on, and it is extended frame by frame until a frame without them, but never beyond the
    length of the split's regular span (10 frames, 6-15, in the real dataset).
    """
    paths = scan_scenes(Path(camera_root), split)
    cameras = {key: read_camera_data(path) if path.is_file() else None for key, path in paths.items()}
    unused_frames = {
        FrameRef(SceneKey(e.split, e.letter, e.scene), e.frame) for e in unused if e.split == FULL_SPLIT[split]
    }
    unused_by_scene: dict[SceneKey, set[int]] = {}
    for ref in unused_frames:
        unused_by_scene.setdefault(ref.scene, set()).add(ref.frame)
    regular = regular_span([c for c in cameras.values() if c])
    scenes, frames = {}, []
    for key, path in paths.items():
        known = set(cameras[key] or ()) | unused_by_scene.get(key, set())
        # Every scene starts where the split's scenes regularly do (frame 6), so a file that lacks
        # its first block still ranks its first frame.
        first = min(known | {regular.start}) if regular else min(known, default=0)
        last = max(known) if known else regular.stop - 1
        used = [f for f in range(first, last + 1) if FrameRef(key, f) not in unused_frames]
        while (future is not None and used and used[-1] == last and last - first + 1 < len(regular)
               and len(frames) + len(used) - 1 in future):
            last += 1
            used.append(last)
        scenes[key] = Scene(key, path, cameras[key], range(first, last + 1))
        frames.extend(FrameRef(key, f) for f in used)
    return SubsetIndex(split, frames, scenes)


def subset_file(split_dir: Path, pattern: str, index: int) -> Path:
    return split_dir / pattern.format(i=f"{index:07d}")


def _indices(directory: Path) -> set[int]:
    if not directory.is_dir():
        return set()
    return {int(m.group(1)) for name in os.listdir(directory) if (m := _INDEX_FILE.match(name))}


def subset_future_indices(split_dir: Path) -> tuple[int, set[int]]:
    """(number of frames, indices with any into_future file) of one subset split directory."""
    frames = _indices(split_dir / "disparity" / "left")
    if not frames:
        raise DataFormatError(split_dir / "disparity" / "left", "no NNNNNNN.pfm files: not a subset split directory")
    future: set[int] = set()
    for pattern in FUTURE_FILES.values():
        future |= _indices(subset_file(split_dir, pattern, 0).parent)
    return max(frames | future) + 1, future


def check_against_subset(index: SubsetIndex, split_dir: Path, count: int, future: set[int]) -> list[int]:
    """The subset's pair indices, after checking the ranking against the subset's own files
    (``count`` frames, ``future`` the indices with into_future files: see subset_future_indices).

    Both the number of frames and which indices hold into_future files must agree with the ranking;
    otherwise the error names the first subset index (and the scene expected there) where they diverge.
    """
    predicted = [index.has_future(i) for i in range(len(index))]
    actual = [i in future for i in range(count)]
    if predicted == actual:
        return sorted(future)
    diverge = next((i for i, (p, a) in enumerate(zip(predicted, actual)) if p != a), min(count, len(index)))
    expected = f"expected {index.frames[diverge]}" if diverge < len(index) else "past the ranking's last frame"
    real = REAL_FRAME_COUNTS[index.split]
    counts = (f"{count} subset frames but the camera data minus all_unused_files.txt ranks {len(index)}"
              if count != len(index) else
              f"the ranking of the camera data minus all_unused_files.txt ({count} frames) disagrees with "
              "the subset's into_future files")
    present = "present" if diverge < count and actual[diverge] else "absent"
    raise DataFormatError(
        split_dir,
        f"{counts} (the real {index.split} split has {real} frames); first divergence at subset index "
        f"{diverge:07d} ({expected}; into_future files {present} in the subset): "
        "check the camera data and the unused-files list",
    )
