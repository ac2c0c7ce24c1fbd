"""One subset pair's raw files -> index-aligned clouds pc1 and flow in the HPL frame (docs/DATA_SPEC.md §A3–A5).

Subset disparities are negative, d = −f·B/Z. A valid pixel (u, v) has both occlusion masks clear and
every value finite (real .flo files hold NaN); it lands at depth Z1 = −f·B/d in frame t and, moved by
the flow (u + fu, v + fv) with disparity d + Δd, at depth Z2 in frame t+1. Points are kept when
0 < Z < max_depth in both frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from egoflow.data_prep.camera import Intrinsics, backproject_hpl
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.flyingthings.index import FRAME_FILES, FUTURE_FILES, subset_file
from egoflow.data_prep.io.flo import read_flo
from egoflow.data_prep.io.label_png import read_occlusion
from egoflow.data_prep.io.pfm import read_pfm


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


@lru_cache(maxsize=4)
def _pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of every pixel, flattened float32 (cached: every pair of a split has the same size)."""
    u = np.arange(width, dtype=np.float32)
    v = np.arange(height, dtype=np.float32)
    return np.tile(u, height), np.repeat(v, width)


def backproject(raw: RawPair, camera: Intrinsics, max_depth: float) -> Cloud:
    """Vectorised back-projection of the valid pixels of one pair."""
    height, width = raw.disparity.shape
    d1 = raw.disparity
    d2 = d1 + raw.disparity_change
    visible = ~(raw.disparity_occluded | raw.flow_occluded)
    # One sum is finite exactly when all its terms are (NaN and ±inf propagate), and d2 holds d1.
    finite = np.isfinite(d2 + raw.flow[..., 0] + raw.flow[..., 1])
    usable = visible & finite
    n_usable = int(np.count_nonzero(usable))
    if np.count_nonzero(usable & (d1 > 0)) * 2 > n_usable:
        raise DataFormatError(
            raw.disparity_path,
            "most disparities are positive, but the subset stores them negative (d = -f*B/Z): "
            "is this the full dataset rather than the DispNet/FlowNet2.0 subset?",
        )
    # Depth limits as disparity limits (0 < Z < max_depth <=> d < −f·B/max_depth), so nothing is
    # divided before the selection.
    near = np.float32(-camera.focal * camera.baseline / max_depth)
    keep = (usable & (d1 < near) & (d2 < near)).ravel()
    # Boolean selection, then arithmetic written straight into the output arrays: fresh
    # temporaries of this size cost more in page faults than the arithmetic itself.
    u, v = (grid[keep] for grid in _pixel_grid(height, width))
    uv = raw.flow.reshape(-1, 2).view(np.float64)[keep.reshape(-1, 1)].view(np.float32).reshape(-1, 2)
    kept = len(u)
    fb = np.float32(-camera.focal * camera.baseline)
    # float32 throughout: the stored clouds are float32, and the flow's rounding (~1e-7 of the
    # depth) is far below any threshold it is used with.
    pc1 = np.empty((kept, 3), dtype=np.float32)
    flow = np.empty((kept, 3), dtype=np.float32)
    depth = np.divide(fb, d1.ravel()[keep])
    backproject_hpl(u, v, depth, camera.focal, camera.cx, camera.cy, out=pc1)
    np.divide(fb, d2.ravel()[keep], out=depth)
    u += uv[:, 0]
    v += uv[:, 1]
    backproject_hpl(u, v, depth, camera.focal, camera.cx, camera.cy, out=flow)  # pc2, until the next line
    flow -= pc1
    counts = {
        "pixels": height * width,
        "occluded": int(height * width - np.count_nonzero(visible)),
        "non_finite": int(np.count_nonzero(visible) - n_usable),
        "beyond_depth": n_usable - kept,
        "kept": kept,
    }
    return Cloud(pc1, flow, (height, width), counts)
