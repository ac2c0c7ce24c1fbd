"""Schema version 1 of the HDF5 pair store (docs/DESIGN.md "HDF5 pair store"): names, dtypes, tolerances, validation.

The same checks serve the writer (refuse a bad record before anything is written)
and ``egoflow prep check`` (find what is wrong in an existing file).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from egoflow.data_prep.coordinates import coordinate_problems

SCHEMA = "egoflow.pairs"
SCHEMA_VERSION = 1
FRAME = "hpl"
KNOWN_DATASETS = ("flyingthings3d", "kitti", "synthetic")

PAIRS_GROUP = "pairs"
# Pairs are written here and moved into /pairs only once complete, so /pairs never holds half a pair.
INCOMPLETE_GROUP = "incomplete"

POINT_DTYPE = np.dtype(np.float32)
MATRIX_DTYPE = np.dtype(np.float64)
REQUIRED_DATASETS = ("pc1",)
# flow may be absent only where pc2 is stored: unlabelled pairs for self-supervised training
OPTIONAL_DATASETS = ("flow", "pc2", "pose")
REQUIRED_PAIR_ATTRS = ("source",)
# The camera of a pair, for the 2-D metrics; absent where the source has no calibration (a KITTI
# import without --calib): `egoflow test` then skips EPE2D / Acc2D.
CAMERA_PAIR_ATTRS = ("proj", "image_size")
FILE_ATTRS = ("schema", "schema_version", "dataset", "split", "frame", "created_by")

# A stored pose comes from %.12g camera matrices (FlyingThings3D), a Kabsch fit (KITTI) or
# exact synthetic motion: all orthonormal to ~1e-12. 1e-6 leaves room for float64 round-off
# of any honest pipeline and still catches a wrong rotation (a float32 round trip gives ~1e-7).
ROTATION_TOL = 1e-6


@dataclass
class PairRecord:
    """One stored pair: what a converter writes and what the reader returns."""

    pair_id: str                 # FlyingThings3D "0000123", KITTI "000010"
    pc1: np.ndarray              # (N, 3) float32, HPL frame
    flow: np.ndarray | None      # (N, 3) float32; None only for unlabelled pairs, which then store pc2
    source: str                  # "TRAIN/A/0000 frame 6->7", "000010"
    proj: np.ndarray | None             # (3, 4) float64; None: no camera known
    image_size: tuple[int, int] | None  # (H, W); None with proj
    pc2: np.ndarray | None = None    # (M, 3) float32; absent: pc2 = pc1 + flow
    pose: np.ndarray | None = None   # (4, 4) float64 relative pose
    masks: dict[str, np.ndarray] = field(default_factory=dict)   # per-point (N,) bool, e.g. "static", "ground"
    attrs: dict[str, float | int | str] = field(default_factory=dict)  # extra group attrs, e.g. pose_rms_m

    @property
    def second_cloud(self) -> np.ndarray:
        """pc2 when stored, else the index-aligned pc1 + flow."""
        return self.pc2 if self.pc2 is not None else self.pc1 + self.flow

    @property
    def labelled(self) -> bool:
        """Whether the pair has ground-truth flow (unlabelled pairs serve self-supervised training only)."""
        return self.flow is not None


def all_finite(array: np.ndarray) -> bool:
    """True when every value of a float array is finite, in one fast pass for the common case: the dot
    product of the values with themselves is NaN or inf as soon as one of them is (BLAS, ~2.5x faster
    than a sum on 10^6 float32 values). Only a non-finite result pays for the exact elementwise test,
    which also clears the false alarm of huge finite values whose squares overflow."""
    flat = array.reshape(-1)
    if flat.dtype.kind != "f":
        return True
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(np.dot(flat, flat)):
            return True
    return bool(np.isfinite(flat).all())


def cloud_problems(name: str, array: np.ndarray, *, rows: int | None = None) -> list[str]:
    """Problems of an (N, 3) float32 cloud (N >= 1, or exactly `rows`), finite and within COORDINATE_LIMIT."""
    if array.dtype != POINT_DTYPE:
        return [f"{name} has dtype {array.dtype}, expected float32"]
    if array.ndim != 2 or array.shape[1] != 3:
        return [f"{name} has shape {array.shape}, expected (N, 3)"]
    if rows is not None and array.shape[0] != rows:
        return [f"{name} has {array.shape[0]} rows, expected {rows} (one per pc1 point)"]
    if array.shape[0] == 0:
        return [f"{name} is empty"]
    return coordinate_problems(name, array)


def pose_problems(pose: np.ndarray, tol: float = ROTATION_TOL) -> list[str]:
    """Problems of a (4, 4) float64 rigid transform: finite, last row (0 0 0 1), R orthonormal with det +1
    within `tol` (a looser one for poses read from float32 files before they are re-orthonormalised)."""
    if pose.dtype != MATRIX_DTYPE:
        return [f"pose has dtype {pose.dtype}, expected float64"]
    if pose.shape != (4, 4):
        return [f"pose has shape {pose.shape}, expected (4, 4)"]
    if not np.isfinite(pose).all():
        return ["pose has non-finite values"]
    problems = []
    if not np.array_equal(pose[3], [0.0, 0.0, 0.0, 1.0]):
        problems.append(f"pose last row is {pose[3].tolist()}, expected [0, 0, 0, 1]")
    rotation = pose[:3, :3]
    off = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    if off > tol:
        problems.append(f"pose rotation is not orthonormal (max |RᵀR - I| = {off:.2e} > {tol:g})")
    det = float(np.linalg.det(rotation))
    if abs(det - 1.0) > tol:
        problems.append(f"pose rotation has det {det:.6g}, expected +1")
    return problems


def proj_problems(proj: np.ndarray) -> list[str]:
    if proj.dtype != MATRIX_DTYPE:
        return [f"proj has dtype {proj.dtype}, expected float64"]
    if proj.shape != (3, 4):
        return [f"proj has shape {proj.shape}, expected (3, 4)"]
    return [] if np.isfinite(proj).all() else ["proj has non-finite values"]


def image_size_problems(image_size: np.ndarray) -> list[str]:
    if image_size.shape != (2,) or not np.issubdtype(image_size.dtype, np.integer):
        return [f"image_size is {image_size.tolist()!r} ({image_size.dtype}), expected two integers (H, W)"]
    return [] if (image_size > 0).all() else [f"image_size {image_size.tolist()} is not positive"]


def mask_problems(name: str, mask: np.ndarray, rows: int) -> list[str]:
    if mask.dtype != np.bool_:
        return [f"mask {name!r} has dtype {mask.dtype}, expected bool"]
    if mask.shape != (rows,):
        return [f"mask {name!r} has shape {mask.shape}, expected ({rows},) (one per pc1 point)"]
    return []


def pair_id_problems(pair_id: object) -> list[str]:
    if not isinstance(pair_id, str) or not pair_id or "/" in pair_id or pair_id in (".", ".."):
        return [f"pair id {pair_id!r} is not a non-empty name without '/'"]
    return []


MISSING_FLOW = "dataset 'flow' is missing (a pair without flow must store pc2)"

RESERVED_NAMES = frozenset(REQUIRED_DATASETS + OPTIONAL_DATASETS + REQUIRED_PAIR_ATTRS + CAMERA_PAIR_ATTRS)


def array_problems(pc1: np.ndarray | None, flow: np.ndarray | None, pc2: np.ndarray | None,
                   pose: np.ndarray | None, proj: np.ndarray | None = None, image_size: np.ndarray | None = None,
                   masks: dict[str, np.ndarray] | None = None) -> list[str]:
    """Everything wrong with one pair's arrays (None: not stored). The one check of a pair's values: the
    writer runs it before a pair is stored, ``prep check`` on every stored pair, and the reader on every
    pair it returns, so ``test``, ``fit`` and ``predict --data`` refuse exactly what ``prep check`` reports."""
    problems = cloud_problems("pc1", pc1) if pc1 is not None else []
    rows = pc1.shape[0] if pc1 is not None and pc1.ndim == 2 else None
    if flow is not None:
        problems += cloud_problems("flow", flow, rows=rows)
    elif pc2 is None:
        problems.append(MISSING_FLOW)
    if pc2 is not None:
        problems += cloud_problems("pc2", pc2)
    if pose is not None:
        problems += pose_problems(pose)
    if proj is not None:
        problems += proj_problems(proj)
    if image_size is not None:
        problems += image_size_problems(image_size)
    if rows is not None:
        for name, mask in (masks or {}).items():
            problems += mask_problems(name, mask, rows)
    return problems


def record_problems(record: PairRecord) -> list[str]:
    """Everything wrong with a record as given (dtypes exact; the writer first casts floating arrays)."""
    problems = pair_id_problems(record.pair_id)
    optional = lambda value: None if value is None else np.asarray(value)  # noqa: E731
    masks = {}
    for name, mask in record.masks.items():
        if name in RESERVED_NAMES or pair_id_problems(name):
            problems.append(f"mask name {name!r} is reserved or not a plain name")
        else:
            masks[name] = np.asarray(mask)
    problems += array_problems(np.asarray(record.pc1), optional(record.flow), optional(record.pc2),
                               optional(record.pose), optional(record.proj), optional(record.image_size), masks)
    if (record.proj is None) != (record.image_size is None):
        problems.append("proj and image_size are stored together or not at all")
    if not isinstance(record.source, str) or not record.source:
        problems.append(f"source {record.source!r} is not a non-empty string")
    for name, value in record.attrs.items():
        if name in RESERVED_NAMES:
            problems.append(f"attribute name {name!r} is reserved")
        elif not isinstance(value, (int, float, str, np.integer, np.floating, np.bool_)):
            problems.append(f"attribute {name!r} has type {type(value).__name__}, expected a number or string")
    return problems


def attr_value(value):
    """An attribute as plain Python, so values read back compare equal to values given."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, (np.ndarray, tuple)):
        return np.asarray(value).tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value
