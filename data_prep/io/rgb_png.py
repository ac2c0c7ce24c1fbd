"""8-bit RGB images (FlyingThings3D image_clean, KITTI image_2 / image_3)."""

from __future__ import annotations

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike
from egoflow.data_prep.io.png_file import read_png, write_png


def read_rgb(path: PathLike, *, expected_shape: tuple[int, int] | None = None) -> np.ndarray:
    """uint8 (H, W, 3) in RGB order."""
    return read_png(path, bit_depth=8, colour_type=2, expected_shape=expected_shape)


def write_rgb(path: PathLike, image: np.ndarray) -> None:
    """Write uint8 (H, W, 3) RGB."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise DataFormatError(path, f"RGB image must be uint8 (H, W, 3), got {image.dtype} {image.shape}")
    write_png(path, image)
