"""The pinhole camera and the HPL frame: intrinsics, the axis flips between camera frames, and the
one back-projection of pixels at a depth into HPL points that every converter and benchmark uses.

Frames (docs/DESIGN.md "Coordinate frame", docs/DATA_SPEC.md §B5): OpenCV camera axes (CV: x right, y down, z
forward), Blender camera axes (BL: x right, y up, z backward) and HPL (x left, y up, z forward).
The flips between them are diagonal ±1 maps, each its own inverse, stored as their sign vectors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CV_TO_HPL = np.array([-1.0, -1.0, 1.0])  # S of docs/DESIGN.md (HPL -> CV is the same flip)
BL_TO_HPL = np.array([-1.0, 1.0, -1.0])  # N of docs/DATA_SPEC.md §B5
BL_TO_CV = BL_TO_HPL * CV_TO_HPL


def flip_matrix(signs: np.ndarray, homogeneous: bool = False) -> np.ndarray:
    """The flip as a (3, 3) matrix, or (4, 4) acting on homogeneous points and poses."""
    return np.diag(np.append(signs, 1.0) if homogeneous else np.asarray(signs, dtype=np.float64))


@dataclass(frozen=True)
class Intrinsics:
    """Square pixels, zero skew, pixel centres at integer (u right, v down); pixels and scene units.

    The defaults are FlyingThings3D's real camera (docs/DATA_SPEC.md §A3). ``width`` and ``height`` may
    stay unset where the image size comes from the files (the converters); ``baseline`` is the
    stereo baseline of the disparities.
    """

    width: int | None = None
    height: int | None = None
    focal: float = 1050.0
    cx: float = 479.5
    cy: float = 269.5
    baseline: float = 1.0

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) K."""
        return self.proj()[:, :3]

    def proj(self) -> np.ndarray:
        """(3, 4) P with [u, v, 1]ᵀ ∝ P · [p_cv ; 1] (docs/DESIGN.md: P acts on S·p_hpl = p_cv)."""
        return np.array(
            [[self.focal, 0.0, self.cx, 0.0], [0.0, self.focal, self.cy, 0.0], [0.0, 0.0, 1.0, 0.0]],
            dtype=np.float64,
        )

    def pixel_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) of every pixel, each (H, W) float64."""
        if self.width is None or self.height is None:
            raise ValueError("Intrinsics without width and height has no pixel grid")
        return np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))


def backproject_hpl(u: np.ndarray, v: np.ndarray, depth: np.ndarray, focal: float, cx: float, cy: float,
                    offset: tuple[float, float, float] = (0.0, 0.0, 0.0), *,
                    out: np.ndarray | None = None) -> np.ndarray:
    """Pixels (u, v) at CV depth Z -> (..., 3) HPL points, in the dtype of ``depth``.

    Inverts P = [[f, 0, cx, P03], [0, f, cy, P13], [0, 0, 1, P23]] (``offset`` = (P03, P13, P23),
    zero for a plain pinhole): x_cv = (u·(Z + P23) − cx·Z − P03) / f, evaluated as
    ((u − cx)·Z + u·P23 − P03) / f, the same value without the cancellation of two ~10⁴ terms, so
    float32 keeps it to a few µm; HPL is (−x_cv, −y_cv, Z). ``out`` (..., 3) receives the points
    without a fresh allocation (at ~10⁶ points fresh temporaries cost more in page faults than
    the arithmetic).
    """
    depth = np.asarray(depth)
    t = depth.dtype.type
    if out is None:
        out = np.empty(depth.shape + (3,), dtype=np.result_type(depth, np.float32))
    p03, p13, p23 = offset
    for axis, pixel, centre, shift in ((0, u, cx, p03), (1, v, cy, p13)):
        column = out[..., axis]
        np.subtract(t(centre), pixel, out=column)  # the HPL sign: −(pixel − centre)
        column *= depth
        if p23:
            column -= pixel * t(p23)
        if shift:
            column += t(shift)
        column /= t(focal)
    out[..., 2] = depth
    return out
