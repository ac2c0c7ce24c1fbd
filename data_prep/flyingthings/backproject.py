"""One subset pair's raw files -> index-aligned clouds pc1 and flow in the HPL frame (DATA_SPEC.md §A3–A5).

Subset disparities are negative, d = −f·B/Z. A valid pixel (u, v) has both occlusion masks clear and
every value finite (real .flo files hold NaN); it lands at depth Z1 = −f·B/d in frame t and, moved by
the flow (u + fu, v + fv) with disparity d + Δd, at depth Z2 in frame t+1. Points are kept when
0 < Z < max_depth in both frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from data_prep.errors import DataFormatError
from data_prep.flyingthings.camera import Intrinsics
from data_prep.flyingthings.index import FRAME_FILES, FUTURE_FILES, subset_file
from data_prep.io import read_flo, read_occlusion, read_pfm


@dataclass
class RawPair:
    """The five left-view arrays of one subset index, all (H, W) (flow (H, W, 2))."""

    disparity: np.ndarray
    disparity_change: np.ndarray
    flow: np.ndarray
    disparity_occluded: np.ndarray
    flow_occluded: np.ndarray
    disparity_path: Path


@dataclass
class Cloud:
    pc1: np.ndarray   # (N, 3) float32, HPL frame
    flow: np.ndarray  # (N, 3) float32
    image_size: tuple[int, int]  # (H, W)
    counts: dict[str, int] = field(default_factory=dict)  # pixels, occluded, non_finite, beyond_depth, kept


def read_raw_pair(split_dir: Path, index: int) -> RawPair:
    """Read and size-check the five files; any problem is a DataFormatError naming the file."""
    files = {name: subset_file(split_dir, pattern, index) for name, pattern in (FRAME_FILES | FUTURE_FILES).items()}
    disparity = read_pfm(files["disparity"])
    if disparity.ndim != 2:
        raise DataFormatError(files["disparity"], f"expected a 1-channel Pf disparity, got shape {disparity.shape}")
    shape = disparity.shape
    change = read_pfm(files["disparity_change"], expected_shape=shape)
    if change.ndim != 2:
        raise DataFormatError(files["disparity_change"], f"expected a 1-channel Pf file, got shape {change.shape}")
    return RawPair(
        disparity=disparity,
        disparity_change=change,
        flow=read_flo(files["flow"], expected_shape=shape),
        disparity_occluded=read_occlusion(files["disparity_occlusions"], expected_shape=shape),
        flow_occluded=read_occlusion(files["flow_occlusions"], expected_shape=shape),
        disparity_path=files["disparity"],
    )


def backproject(raw: RawPair, camera: Intrinsics, max_depth: float) -> Cloud:
    """Vectorised back-projection of the valid pixels of one pair."""
    height, width = raw.disparity.shape
    d1 = raw.disparity
    d2 = d1 + raw.disparity_change
    fu, fv = raw.flow[..., 0], raw.flow[..., 1]
    visible = ~(raw.disparity_occluded | raw.flow_occluded)
    finite = np.isfinite(d2) & np.isfinite(fu) & np.isfinite(fv)  # d2 is non-finite wherever d1 is
    usable = visible & finite
    if np.count_nonzero(d1[usable] > 0) * 2 > np.count_nonzero(usable):
        raise DataFormatError(
            raw.disparity_path,
            "most disparities are positive, but the subset stores them negative (d = -f*B/Z): "
            "is this the full dataset rather than the DispNet/FlowNet2.0 subset?",
        )
    # Depth limits as disparity limits (Z < max_depth <=> d < −f·B/max_depth < 0), so no division
    # happens before the selection.
    near = -camera.focal * camera.baseline / max_depth
    keep = usable & (d1 < near) & (d2 < near)
    pixel = np.flatnonzero(keep)
    v, u = np.divmod(pixel, width)
    fb = camera.focal * camera.baseline
    z1 = -fb / d1.ravel()[pixel].astype(np.float64)
    z2 = -fb / d2.ravel()[pixel].astype(np.float64)
    # HPL = (−X, −Y, Z) of the CV point (X, Y, Z) = ((u − cx)·Z/f, (v − cy)·Z/f, Z).
    pc1 = np.empty((pixel.size, 3), dtype=np.float64)
    pc1[:, 0] = (camera.cx - u) * (z1 / camera.focal)
    pc1[:, 1] = (camera.cy - v) * (z1 / camera.focal)
    pc1[:, 2] = z1
    pc2 = np.empty_like(pc1)
    pc2[:, 0] = (camera.cx - u - fu.ravel()[pixel]) * (z2 / camera.focal)
    pc2[:, 1] = (camera.cy - v - fv.ravel()[pixel]) * (z2 / camera.focal)
    pc2[:, 2] = z2
    counts = {
        "pixels": height * width,
        "occluded": int(np.count_nonzero(~visible)),
        "non_finite": int(np.count_nonzero(visible & ~finite)),
        "beyond_depth": int(np.count_nonzero(usable) - pixel.size),
        "kept": int(pixel.size),
    }
    return Cloud(pc1.astype(np.float32), (pc2 - pc1).astype(np.float32), (height, width), counts)
