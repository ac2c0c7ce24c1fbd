"""KITTI devkit mapping/train_mapping.txt: one line per training scene, "date drive frame" or empty.

Scene i is used for evaluation iff line i (0-based) is non-empty (200 lines, 142 non-empty).
"""

from __future__ import annotations

import re

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, read_text

# e.g. "2011_09_26 2011_09_26_drive_0009_sync 0000000384"
ENTRY = re.compile(r"^\d{4}_\d{2}_\d{2} \S+ \d+$")


def read_train_mapping(path: PathLike, *, expected_lines: int | None = None) -> list[str]:
    """One entry per line, "" for an empty line."""
    entries = [" ".join(line.split()) for line in read_text(path).splitlines()]
    for number, entry in enumerate(entries, start=1):
        if entry and not ENTRY.match(entry):
            raise DataFormatError(path, f"line {number}: expected 'date drive frame', got {entry[:60]!r}")
    if expected_lines is not None and len(entries) != expected_lines:
        raise DataFormatError(path, f"{len(entries)} lines, expected {expected_lines}")
    return entries


def kept_scene_indices(entries: list[str]) -> list[int]:
    """0-based indices of the scenes with a mapping entry."""
    return [index for index, entry in enumerate(entries) if entry]
