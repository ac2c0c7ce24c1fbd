"""FlyingThings3D camera_data.txt: blocks "Frame N" / "L" + 16 floats / "R" + 16 floats / blank.

Matrices are camera-to-world (Blender camera axes), row-major 4x4. Files may miss frames, so blocks
are found by their "Frame N" line and never by position.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, read_text, write_atomic

FRAME_LINE = re.compile(r"^Frame (\d+)$")
_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """Camera-to-world 4x4 float64 matrices of the left and right camera at one frame."""

    left: np.ndarray
    right: np.ndarray


def _matrix(path: PathLike, number: int, side: str, tokens: list[str]) -> np.ndarray:
    if len(tokens) != 16:
        raise DataFormatError(path, f"line {number}: expected 16 numbers after {side}, got {len(tokens)}")
    try:
        matrix = np.array([float(t) for t in tokens], dtype=np.float64).reshape(4, 4)
    except ValueError:
        raise DataFormatError(path, f"line {number}: non-numeric camera matrix entry") from None
    if not np.isfinite(matrix).all():
        raise DataFormatError(path, f"line {number}: camera matrix is not finite")
    if not np.allclose(matrix[3], _BOTTOM_ROW, rtol=0.0, atol=1e-6):
        raise DataFormatError(path, f"line {number}: camera matrix bottom row is {matrix[3].tolist()}, not 0 0 0 1")
    return matrix


def read_camera_data(path: PathLike) -> dict[int, CameraFrame]:
    """Frame number -> CameraFrame, in file order."""
    matrices: dict[int, dict[str, np.ndarray]] = {}
    current: int | None = None
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        header = FRAME_LINE.match(line)
        if header:
            current = int(header.group(1))
            if current in matrices:
                raise DataFormatError(path, f"line {number}: Frame {current} appears twice")
            matrices[current] = {}
            continue
        side, *tokens = line.split()
        if side not in ("L", "R"):
            raise DataFormatError(path, f"line {number}: unexpected line {line[:40]!r}")
        if current is None:
            raise DataFormatError(path, f"line {number}: {side} line before any 'Frame N' line")
        if side in matrices[current]:
            raise DataFormatError(path, f"line {number}: second {side} line in Frame {current}")
        matrices[current][side] = _matrix(path, number, side, tokens)
    if not matrices:
        raise DataFormatError(path, "no 'Frame N' blocks")
    incomplete = [frame for frame, sides in matrices.items() if len(sides) != 2]
    if incomplete:
        raise DataFormatError(path, f"Frame {incomplete[0]} lacks its L or R line")
    return {frame: CameraFrame(sides["L"], sides["R"]) for frame, sides in matrices.items()}


def write_camera_data(path: PathLike, frames: Mapping[int, CameraFrame]) -> None:
    """Write the blocks in the mapping's order, numbers as "%.12g"."""
    blocks = []
    for frame, camera in frames.items():
        if int(frame) != frame or frame < 0:
            raise DataFormatError(path, f"bad frame number {frame!r}")
        rows = [f"Frame {int(frame)}"]
        for side, matrix in (("L", camera.left), ("R", camera.right)):
            matrix = np.asarray(matrix, dtype=np.float64)
            if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
                raise DataFormatError(path, f"Frame {frame} {side}: need a finite 4x4 matrix, got shape {matrix.shape}")
            rows.append(side + " " + " ".join("%.12g" % v for v in matrix.ravel()))
        blocks.append("\n".join(rows) + "\n\n")
    write_atomic(path, "".join(blocks).encode("ascii"))
