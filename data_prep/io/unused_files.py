"""FlyingThings3D all_unused_files.txt: lines like "TRAIN/A/0005/left/0006.png".

The subset excludes these full-dataset frames; its sequential index is the rank of the rest.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, read_text, write_atomic

LINE = re.compile(r"^(TRAIN|TEST)/([A-Z])/(\d+)/(left|right)/(\d+)\.png$")


@dataclass(frozen=True, order=True)
class UnusedEntry:
    """One excluded image of the full dataset."""

    split: str  # "TRAIN" or "TEST"
    letter: str  # "A", "B" or "C"
    scene: int
    view: str  # "left" or "right"
    frame: int

    def __str__(self) -> str:
        return f"{self.split}/{self.letter}/{self.scene:04d}/{self.view}/{self.frame:04d}.png"


def read_unused_files(path: PathLike) -> list[UnusedEntry]:
    """Entries in file order; blank lines are skipped, anything else malformed raises."""
    entries = []
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        match = LINE.match(line)
        if not match:
            raise DataFormatError(path, f"line {number}: expected e.g. 'TRAIN/A/0005/left/0006.png', got {line[:60]!r}")
        split, letter, scene, view, frame = match.groups()
        entries.append(UnusedEntry(split, letter, int(scene), view, int(frame)))
    return entries


def write_unused_files(path: PathLike, entries: Iterable[UnusedEntry]) -> None:
    """One line per entry, in the given order."""
    lines = []
    for entry in entries:
        text = str(entry)
        if not LINE.match(text):
            raise DataFormatError(path, f"cannot write unused-file entry {entry!r}")
        lines.append(text + "\n")
    write_atomic(path, "".join(lines).encode("ascii"))
