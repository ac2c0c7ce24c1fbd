"""KITTI calib_cam_to_cam.txt: "KEY: values" lines.

Only the requested keys are parsed: other lines may legitimately hold colons
("calib_time: 09-Jan-2012 13:57:47") or be corrupt (a broken P_rect_00 in a known copy).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, read_text, write_atomic

# Keys with a fixed shape; every other requested key is returned 1-D.
SHAPES: dict[str, tuple[int, ...]] = {"P_rect_02": (3, 4), "P_rect_03": (3, 4), "S_rect_02": (2,), "S_rect_03": (2,)}


def read_calib_cam_to_cam(
    path: PathLike, keys: Iterable[str] = ("P_rect_02", "S_rect_02")
) -> dict[str, np.ndarray]:
    """float64 arrays for the requested keys: P_rect_0x (3, 4), S_rect_0x (2,) = (W, H), others 1-D."""
    wanted = tuple(keys)
    found: dict[str, tuple[int, str]] = {}
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        key, colon, values = line.partition(":")
        key = key.strip()
        if colon and key in wanted:
            if key in found:
                raise DataFormatError(path, f"key {key!r} appears twice (lines {found[key][0]} and {number})")
            found[key] = (number, values)
    missing = [key for key in wanted if key not in found]
    if missing:
        raise DataFormatError(path, f"missing calibration key(s) {', '.join(missing)}")
    return {key: _parse_values(path, key, *found[key]) for key in wanted}


def _parse_values(path: PathLike, key: str, number: int, text: str) -> np.ndarray:
    try:
        values = np.array([float(token) for token in text.split()], dtype=np.float64)
    except ValueError:
        raise DataFormatError(path, f"line {number}: {key} has a non-numeric value in {text.strip()[:60]!r}") from None
    if values.size == 0 or not np.isfinite(values).all():
        raise DataFormatError(path, f"line {number}: {key} must hold finite numbers, got {text.strip()[:60]!r}")
    shape = SHAPES.get(key, values.shape)
    if values.size != int(np.prod(shape)):
        raise DataFormatError(path, f"line {number}: {key} has {values.size} values, expected {int(np.prod(shape))}")
    return values.reshape(shape)


def rectified_image_size(path: PathLike, s_rect: np.ndarray) -> tuple[int, int]:
    """(H, W) from a read S_rect_02 = (W, H), which must be whole positive numbers (else a DataFormatError
    naming ``path``, the calib file)."""
    width, height = (float(v) for v in s_rect)
    if width != round(width) or height != round(height) or width < 1 or height < 1:
        raise DataFormatError(path, f"S_rect_02 = {width:g} {height:g} is not a whole image size (W H)")
    return int(height), int(width)


def write_calib_cam_to_cam(path: PathLike, entries: Mapping[str, str | np.ndarray]) -> None:
    """Write "KEY: v v v" lines in order: arrays flattened row-major as "%.6e", strings verbatim."""
    lines = []
    for key, value in entries.items():
        if not key or any(c in key for c in ":\n\r") or key != key.strip():
            raise DataFormatError(path, f"bad calibration key {key!r}")
        if isinstance(value, str):
            if "\n" in value or "\r" in value:
                raise DataFormatError(path, f"calibration value for {key} spans several lines")
            text = value
        else:
            try:
                array = np.asarray(value, dtype=np.float64).ravel()
            except (TypeError, ValueError):
                raise DataFormatError(path, f"calibration value for {key} is neither text nor numbers") from None
            if not np.isfinite(array).all():
                raise DataFormatError(path, f"calibration value for {key} is not finite")
            text = " ".join("%.6e" % v for v in array)
        lines.append(f"{key}: {text}\n")
    write_atomic(path, "".join(lines).encode("utf-8"))
