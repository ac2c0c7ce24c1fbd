"""KITTI Scene Flow 2015 16-bit PNGs (devkit readme).

Disparity: uint16 grey, disp = I / 256, I = 0 invalid.
Flow: uint16 RGB = (u, v, valid) with u = (I - 2**15) / 64 and valid in {0, 1}.
Pixels marked invalid read back as 0.
"""

from __future__ import annotations

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, as_array
from egoflow.data_prep.io.png_file import read_png, write_png

DISPARITY_SCALE = 256.0
FLOW_SCALE = 64.0
FLOW_OFFSET = 2.0**15
_UINT16_MAX = 65535


def read_kitti_disparity(
    path: PathLike, *, expected_shape: tuple[int, int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(disparity float32 (H, W) in pixels, valid bool (H, W))."""
    raw = read_png(path, bit_depth=16, colour_type=0, expected_shape=expected_shape)
    return raw * np.float32(1.0 / DISPARITY_SCALE), raw != 0  # exact: the scale is a power of two


def _valid_mask(path: PathLike, valid: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    valid = np.asarray(valid)
    if valid.dtype != np.bool_ or valid.shape != shape:
        raise DataFormatError(path, f"valid must be bool {shape}, got {valid.dtype} {valid.shape}")
    return valid


def _encode(
    path: PathLike, values: np.ndarray, valid: np.ndarray, *, scale: float, offset: float, lowest: int, what: str
) -> np.ndarray:
    """round(values * scale + offset) as uint16 where valid, 0 elsewhere; refuses what cannot be held."""
    codes = np.where(valid, np.rint(values * scale + offset), 0.0)
    bad = valid & ~((codes >= lowest) & (codes <= _UINT16_MAX))
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise DataFormatError(
            path,
            f"{int(bad.sum())} valid {what} value(s) outside the encodable range "
            f"(code {lowest}..{_UINT16_MAX}), first at index {first}: {values[first]}",
        )
    return codes.astype(np.uint16)


def write_kitti_disparity(path: PathLike, disparity: np.ndarray, valid: np.ndarray) -> None:
    """Write round(disp * 256); invalid pixels become 0. A valid disparity that is negative,
    non-finite, above 65535/256 or would round to the invalid code 0 (below 1/512 px) raises."""
    disparity = as_array(path, disparity, "disparity").astype(np.float64)
    if disparity.ndim != 2:
        raise DataFormatError(path, f"disparity must be (H, W), got shape {disparity.shape}")
    valid = _valid_mask(path, valid, disparity.shape)
    write_png(path, _encode(path, disparity, valid, scale=DISPARITY_SCALE, offset=0.0, lowest=1, what="disparity"))


def read_kitti_flow(
    path: PathLike, *, expected_shape: tuple[int, int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(flow float32 (H, W, 2) = [u, v] in pixels, valid bool (H, W))."""
    bgr = read_png(path, bit_depth=16, colour_type=2, expected_shape=expected_shape, bgr=True)
    valid = bgr[..., 0] != 0
    flow = np.empty(valid.shape + (2,), dtype=np.float32)
    for channel, decoded in ((0, 2), (1, 1)):  # (u, v) = file channels 0, 1 = OpenCV channels 2, 1
        np.subtract(bgr[..., decoded], np.float32(FLOW_OFFSET), out=flow[..., channel], dtype=np.float32)
    flow *= np.float32(1.0 / FLOW_SCALE)  # exact: the scale is a power of two
    np.copyto(flow, np.float32(0.0), where=~valid[..., None])
    return flow, valid


def write_kitti_flow(path: PathLike, flow: np.ndarray, valid: np.ndarray) -> None:
    """Write (u, v) * 64 + 2**15 rounded, valid as 0/1; invalid pixels become (0, 0, 0) as in the
    devkit. A valid flow outside [-512, 512) px or non-finite raises instead of being clipped."""
    flow = as_array(path, flow, "flow").astype(np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise DataFormatError(path, f"flow must be (H, W, 2), got shape {flow.shape}")
    valid = _valid_mask(path, valid, flow.shape[:2])
    codes = _encode(path, flow, valid[..., None], scale=FLOW_SCALE, offset=FLOW_OFFSET, lowest=0, what="flow")
    write_png(path, np.dstack([codes, valid.astype(np.uint16)]))
