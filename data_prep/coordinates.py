"""The bound on point coordinates that every reader of clouds applies: stored pairs (the pair schema), point
files (egoflow.data_prep.io.point_files) and the Python API's arrays.

Its own module because both the readers of raw files and the pair store use it, and the store already builds
on the readers.
"""

from __future__ import annotations

import numpy as np

# No coordinate or flow component of a stored cloud lies beyond this many metres (scene units for
# FlyingThings3D): every converter keeps points nearer than tens of metres, and a value such as 1e30 is
# no measurement (its square overflows float32 in the lattice and the losses, and every metric is NaN).
COORDINATE_LIMIT = 1e6


def coordinate_problems(name: str, array: np.ndarray) -> list[str]:
    """Rows of an (N, C) float cloud with a non-finite value or one beyond ±COORDINATE_LIMIT. The common
    case costs one BLAS pass: a finite sum of squares within COORDINATE_LIMIT² bounds every value (see
    egoflow.data_prep.store.schema.all_finite); only a cloud that fails it pays for the exact row-wise test."""
    flat = array.reshape(-1)
    with np.errstate(over="ignore", invalid="ignore"):
        energy = np.dot(flat, flat)
    if np.isfinite(energy) and energy <= COORDINATE_LIMIT ** 2:
        return []
    rows = array.reshape(len(array), -1)
    finite = np.isfinite(rows).all(axis=1)
    with np.errstate(invalid="ignore"):
        far = finite & (np.abs(rows) > COORDINATE_LIMIT).any(axis=1)
    problems = [f"{name} has {np.count_nonzero(~finite)} non-finite row(s)"] if not finite.all() else []
    if far.any():
        problems.append(f"{name} has {np.count_nonzero(far)} row(s) with a value beyond ±{COORDINATE_LIMIT:g} "
                        f"(first: row {int(np.argmax(far))}); coordinates are metres")
    return problems
