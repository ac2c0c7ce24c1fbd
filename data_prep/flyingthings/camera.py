"""The subset's pinhole camera: intrinsics, baseline and the projection stored with every pair."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pixels and scene units; the defaults are the real dataset's (DATA_SPEC.md §A3)."""

    focal: float = 1050.0
    cx: float = 479.5
    cy: float = 269.5
    baseline: float = 1.0

    def proj(self) -> np.ndarray:
        """(3, 4) P with [u, v, 1]ᵀ ∝ P · [p_cv ; 1] (DESIGN.md: P acts on S·p_hpl = p_cv)."""
        return np.array(
            [[self.focal, 0.0, self.cx, 0.0], [0.0, self.focal, self.cy, 0.0], [0.0, 0.0, 1.0, 0.0]],
            dtype=np.float64,
        )
