"""Middlebury .flo optical flow: float32 magic 202021.25 ("PIEH"), int32 W, int32 H, then
H*W*(u, v) float32, little-endian, rows top-to-bottom. u points right, v down, in pixels."""

from __future__ import annotations

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, as_array, check_finite, check_shape, read_bytes, write_atomic

MAGIC = b"PIEH"  # the little-endian bytes of float32 202021.25
_HEADER = 12
_MAX_SIDE = 1 << 16


def read_flo(
    path: PathLike, *, require_finite: bool = False, expected_shape: tuple[int, int] | None = None
) -> np.ndarray:
    """float32 (H, W, 2) = [u, v]; NaN is kept (some FlyingThings3D files hold it) unless require_finite."""
    data = read_bytes(path)
    if len(data) < _HEADER:
        raise DataFormatError(path, f"truncated .flo header ({len(data)} bytes, need {_HEADER})")
    if data[:4] != MAGIC:
        raise DataFormatError(path, f"bad .flo magic {data[:4]!r}, expected {MAGIC!r} (202021.25)")
    width, height = (int(v) for v in np.frombuffer(data, dtype="<i4", count=2, offset=4))
    if not (0 < width <= _MAX_SIDE and 0 < height <= _MAX_SIDE):
        raise DataFormatError(path, f"bad .flo size {width}x{height}")
    expected = height * width * 2 * 4
    found = len(data) - _HEADER
    if found != expected:
        problem = "truncated .flo data" if found < expected else "trailing bytes after .flo data"
        raise DataFormatError(path, f"{problem}: {found} bytes, {width}x{height}x2 float32 needs {expected}")
    flow = np.frombuffer(data, dtype="<f4", offset=_HEADER).reshape(height, width, 2).astype(np.float32)
    check_shape(path, flow.shape, expected_shape)
    if require_finite:
        check_finite(path, flow, "flow")
    return flow


def write_flo(path: PathLike, flow: np.ndarray) -> None:
    """Write (H, W, 2) [u, v] as float32; NaN is written as is (the fixtures need it)."""
    flow = as_array(path, flow, "flow")
    if flow.ndim != 3 or flow.shape[2] != 2 or 0 in flow.shape:
        raise DataFormatError(path, f"flow must be (H, W, 2), got shape {flow.shape}")
    header = MAGIC + np.array([flow.shape[1], flow.shape[0]], dtype="<i4").tobytes()
    write_atomic(path, header + flow.astype("<f4").tobytes())
