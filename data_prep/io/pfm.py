"""PFM: "Pf" (1 channel) or "PF" (3 channels, RGB) float32 images, rows stored bottom-to-top.

Header: three ASCII lines, magic, "W H", scale (negative = little-endian; the magnitude is ignored,
as every reader of the datasets does).
"""

from __future__ import annotations

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, as_array, check_finite, check_shape, read_bytes, write_atomic

_CHANNELS = {b"Pf": 1, b"PF": 3}
# The largest side we accept; a header beyond it is corrupt, not an image worth allocating.
_MAX_SIDE = 1 << 16


def _header(path: PathLike, data: bytes) -> tuple[int, int, int, str, int]:
    """(channels, height, width, numpy byte order, offset of the pixel data)."""
    # Only the first 3 lines: splitting the whole file would copy megabytes of pixels.
    ends = []
    for _ in range(3):
        end = data.find(b"\n", ends[-1] + 1 if ends else 0, 256)
        if end < 0:
            raise DataFormatError(path, "truncated PFM header (expected 3 lines)")
        ends.append(end)
    magic, size, scale = (data[a + 1 : b].strip() for a, b in zip([-1] + ends[:2], ends))
    if magic not in _CHANNELS:
        raise DataFormatError(path, f"bad PFM magic {magic[:16]!r}, expected b'Pf' or b'PF'")
    try:
        width, height = (int(tok) for tok in size.split())
        scale_value = float(scale)
    except ValueError:
        raise DataFormatError(path, f"bad PFM header: size {size[:32]!r}, scale {scale[:32]!r}") from None
    if not (0 < width <= _MAX_SIDE and 0 < height <= _MAX_SIDE):
        raise DataFormatError(path, f"bad PFM size {width}x{height}")
    if scale_value == 0 or not np.isfinite(scale_value):
        raise DataFormatError(path, f"bad PFM scale {scale_value} (sign gives the byte order)")
    return _CHANNELS[magic], height, width, "<" if scale_value < 0 else ">", ends[2] + 1


def read_pfm(
    path: PathLike, *, require_finite: bool = False, expected_shape: tuple[int, int] | None = None
) -> np.ndarray:
    """float32 (H, W) for "Pf" or (H, W, 3) RGB for "PF", rows top-to-bottom."""
    data = read_bytes(path)
    channels, height, width, order, offset = _header(path, data)
    expected = height * width * channels * 4
    found = len(data) - offset
    if found != expected:
        problem = "truncated PFM data" if found < expected else "trailing bytes after PFM data"
        raise DataFormatError(path, f"{problem}: {found} bytes, {width}x{height}x{channels} float32 needs {expected}")
    shape = (height, width) if channels == 1 else (height, width, 3)
    pixels = np.frombuffer(data, dtype=order + "f4", offset=offset).reshape(shape)
    image = np.ascontiguousarray(np.flipud(pixels), dtype=np.float32)
    check_shape(path, image.shape, expected_shape)
    if require_finite:
        check_finite(path, image, "PFM")
    return image


def write_pfm(path: PathLike, array: np.ndarray, *, little_endian: bool = True) -> None:
    """Write (H, W) as "Pf" or (H, W, 3) RGB as "PF", in the datasets' layout (scale -1.0 / 1.0)."""
    image = as_array(path, array, "PFM image")
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)) or 0 in image.shape:
        raise DataFormatError(path, f"PFM image must be (H, W) or (H, W, 3), got shape {image.shape}")
    magic = b"Pf" if image.ndim == 2 else b"PF"
    header = b"%s\n%d %d\n%s\n" % (magic, image.shape[1], image.shape[0], b"-1.0" if little_endian else b"1.0")
    pixels = np.flipud(image).astype("<f4" if little_endian else ">f4")
    write_atomic(path, header + pixels.tobytes())
