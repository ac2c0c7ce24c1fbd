"""PNG container checks and pixel coding shared by the PNG formats.

The header is parsed here (not guessed from the decoded array) so that a wrong bit depth or colour
type is reported as such, and a truncated file is caught before libpng quietly returns a partial
image. Pixels are decoded and encoded by OpenCV; arrays here are always in file channel order (RGB).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import cv2
import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, check_shape, read_bytes, write_atomic

SIGNATURE = b"\x89PNG\r\n\x1a\n"
COLOUR_TYPES = {0: "greyscale", 2: "RGB", 3: "palette", 4: "greyscale+alpha", 6: "RGBA"}
_CHANNELS = {0: 1, 2: 3}


@dataclass(frozen=True)
class PngHeader:
    width: int
    height: int
    bit_depth: int
    colour_type: int

    def describe(self) -> str:
        return f"{self.bit_depth}-bit {COLOUR_TYPES.get(self.colour_type, f'colour type {self.colour_type}')}"


def parse_png(path: PathLike, data: bytes) -> PngHeader:
    """The IHDR fields, after checking the signature and that the chunk sequence reaches IEND."""
    if data[:8] != SIGNATURE:
        raise DataFormatError(path, f"not a PNG file (signature {data[:8]!r})")
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise DataFormatError(path, "truncated PNG or missing IHDR header")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", data[16:26])
    offset = 8
    # Walk the chunks (a handful per file) to prove the file is complete.
    while True:
        if offset + 12 > len(data):
            raise DataFormatError(path, f"truncated PNG: file ends at byte {len(data)} before IEND")
        length, kind = struct.unpack(">I4s", data[offset : offset + 8])
        offset += 12 + length
        if offset > len(data):
            raise DataFormatError(path, f"truncated PNG: {kind!r} chunk runs past the end of the file")
        if kind == b"IEND":
            return PngHeader(width, height, bit_depth, colour_type)


def read_png(
    path: PathLike,
    *,
    bit_depth: int,
    colour_type: int,
    expected_shape: tuple[int, int] | None = None,
    bgr: bool = False,
) -> np.ndarray:
    """Pixels of a PNG that must have exactly this bit depth and colour type (0 grey, 2 RGB).

    Colour comes back in file order (RGB), or with ``bgr=True`` in OpenCV's decoded order, which
    saves a copy of the image for a caller that picks its channels by index anyway.
    """
    data = read_bytes(path)
    header = parse_png(path, data)
    wanted = PngHeader(header.width, header.height, bit_depth, colour_type)
    if (header.bit_depth, header.colour_type) != (bit_depth, colour_type):
        raise DataFormatError(path, f"{header.describe()} PNG, expected {wanted.describe()}")
    check_shape(path, (header.height, header.width), expected_shape)
    pixels = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    dtype = np.uint8 if bit_depth == 8 else np.uint16
    shape = (header.height, header.width) + (() if _CHANNELS[colour_type] == 1 else (3,))
    if pixels is None or pixels.dtype != dtype or pixels.shape != shape:
        raise DataFormatError(path, "corrupt PNG data (cannot be decoded)")
    return pixels if pixels.ndim == 2 or bgr else np.ascontiguousarray(pixels[..., ::-1])


def write_png(path: PathLike, pixels: np.ndarray) -> None:
    """Write uint8/uint16 (H, W) greyscale or (H, W, 3) RGB pixels."""
    if pixels.dtype not in (np.uint8, np.uint16):
        raise DataFormatError(path, f"PNG pixels must be uint8 or uint16, got {pixels.dtype}")
    if not (pixels.ndim == 2 or (pixels.ndim == 3 and pixels.shape[2] == 3)) or 0 in pixels.shape:
        raise DataFormatError(path, f"PNG pixels must be (H, W) or (H, W, 3), got shape {pixels.shape}")
    bgr = pixels if pixels.ndim == 2 else np.ascontiguousarray(pixels[..., ::-1])
    ok, encoded = cv2.imencode(".png", bgr)
    if not ok:
        raise DataFormatError(path, "OpenCV could not encode the PNG")
    write_atomic(path, encoded.tobytes())
