"""8-bit single-channel label PNGs: FlyingThings3D occlusion masks and the KITTI obj_map."""

from __future__ import annotations

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, as_array
from egoflow.data_prep.io.png_file import read_png, write_png


def read_occlusion(path: PathLike, *, expected_shape: tuple[int, int] | None = None) -> np.ndarray:
    """bool (H, W), True = occluded; any nonzero value counts (the datasets use 255)."""
    return read_png(path, bit_depth=8, colour_type=0, expected_shape=expected_shape) != 0


def write_occlusion(path: PathLike, mask: np.ndarray) -> None:
    """Write a boolean (H, W) mask as uint8 0 / 255."""
    mask = np.asarray(mask)
    if mask.dtype != np.bool_ or mask.ndim != 2:
        raise DataFormatError(path, f"occlusion mask must be bool (H, W), got {mask.dtype} {mask.shape}")
    write_png(path, mask.astype(np.uint8) * np.uint8(255))


def read_obj_map(path: PathLike, *, expected_shape: tuple[int, int] | None = None) -> np.ndarray:
    """uint8 (H, W): 0 = background, k > 0 = the k-th object fitted with a CAD model."""
    return read_png(path, bit_depth=8, colour_type=0, expected_shape=expected_shape)


def write_obj_map(path: PathLike, labels: np.ndarray) -> None:
    """Write integer (H, W) labels in 0..255 as uint8."""
    labels = as_array(path, labels, "obj_map")
    if labels.ndim != 2 or labels.dtype.kind not in "biu":
        raise DataFormatError(path, f"obj_map must be integer (H, W), got {labels.dtype} {labels.shape}")
    if labels.size and (labels.min() < 0 or labels.max() > 255):
        raise DataFormatError(path, f"obj_map labels must be in 0..255, got {labels.min()}..{labels.max()}")
    write_png(path, labels.astype(np.uint8))
