"""Point clouds from the files people hold: .npy, .ply, .pcd and KITTI Velodyne .bin.

``read_point_file`` returns the (N, 3) float32 x, y, z of any of them (extra columns such as
intensity are dropped) and refuses an unreadable, empty, mis-shaped (or transposed), non-finite or
out-of-bound (``COORDINATE_LIMIT``) file with a
``DataFormatError`` naming it. PLY and PCD go through well-kept libraries (plyfile, pypcd4), which
are imported only when such a file is read. ``write_ply`` writes points with per-vertex values.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import PathLike, check_finite, require_file, write_atomic
from egoflow.data_prep.coordinates import coordinate_problems

POINT_SUFFIXES = (".npy", ".ply", ".pcd", ".bin")
# A KITTI Velodyne scan is a flat float32 file of (x, y, z, reflectance) rows.
VELODYNE_COLUMNS = 4


_NPY_MAGIC, _ZIP_MAGIC = b"\x93NUMPY", b"PK\x03\x04"  # a .npy array's first bytes, a .npz archive's


def load_npy(path: PathLike) -> np.ndarray:
    """The array of a .npy file (no pickles); an unreadable or truncated file is a DataFormatError."""
    path = Path(path)
    require_file(path)
    with open(path, "rb") as f:
        head = f.read(len(_NPY_MAGIC))
    # np.load reads whatever lacks both headers as a pickle, and then blames pickling for a text file
    if not head.startswith((_NPY_MAGIC, _ZIP_MAGIC)):
        raise DataFormatError(path, "not a readable .npy array: the file is empty" if not head else
                              f"not a readable .npy array: no NumPy header (the file starts {head!r})")
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise DataFormatError(path, f"not a readable .npy array ({err})") from None
    if isinstance(array, np.lib.npyio.NpzFile):  # np.load reads by content, not by name
        names = ", ".join(array.files) or "none"
        array.close()
        raise DataFormatError(path, f"a .npz archive (arrays: {names}), not a .npy array; save one cloud with "
                                    "np.save")
    return array


def transposed_problem(shape: tuple[int, ...]) -> str | None:
    """Why an (N, C) array looks like a cloud stored as (C, N): 3 or 4 rows (x, y, z and perhaps an
    intensity) and more columns than rows. Read as it is, it would be 3 or 4 points of N values each."""
    if len(shape) == 2 and shape[0] in (3, 4) and shape[1] > shape[0]:
        return (f"shape {shape} looks transposed ({shape[0]} rows of {shape[1]} values): a cloud is one point "
                f"per row, (N, 3) or (N, >=3); save array.T")
    return None


def _xyz_columns(path: Path, array: np.ndarray) -> np.ndarray:
    if array.dtype.kind not in "iuf":
        raise DataFormatError(path, f"dtype {array.dtype}, expected numbers")
    if array.ndim != 2 or array.shape[1] < 3:
        raise DataFormatError(path, f"shape {array.shape}, expected (N, 3) or (N, >=3) with x, y, z first")
    transposed = transposed_problem(array.shape)
    if transposed:
        raise DataFormatError(path, transposed)
    return array[:, :3]


def _read_npy(path: Path) -> np.ndarray:
    return _xyz_columns(path, load_npy(path))


def _read_bin(path: Path) -> np.ndarray:
    size = path.stat().st_size
    if size % (4 * VELODYNE_COLUMNS):
        raise DataFormatError(path, f"{size} bytes is not a whole number of float32 (x, y, z, reflectance) rows")
    try:
        flat = np.fromfile(path, dtype="<f4")
    except OSError as err:
        raise DataFormatError(path, f"cannot read: {err.strerror or err}") from None
    return flat.reshape(-1, VELODYNE_COLUMNS)[:, :3]


def _named_xyz(path: Path, names: list[str], column) -> np.ndarray:
    missing = [axis for axis in "xyz" if axis not in names]
    if missing:
        raise DataFormatError(path, f"no {', '.join(missing)} field (fields: {', '.join(names) or 'none'})")
    return np.stack([np.asarray(column(axis)) for axis in "xyz"], axis=1)


def _read_ply(path: Path) -> np.ndarray:
    from plyfile import PlyData, PlyParseError

    try:
        ply = PlyData.read(str(path))
    except (PlyParseError, ValueError, OSError, EOFError, UnicodeDecodeError) as err:
        raise DataFormatError(path, f"not a readable PLY file ({err})") from None
    if "vertex" not in ply:
        raise DataFormatError(path, "no 'vertex' element")
    vertex = ply["vertex"].data
    return _named_xyz(path, list(vertex.dtype.names or ()), lambda axis: vertex[axis])


def _read_pcd(path: Path) -> np.ndarray:
    from pypcd4 import PointCloud

    try:
        cloud = PointCloud.from_path(path)
    except (ValueError, OSError, EOFError, KeyError, IndexError, UnicodeDecodeError) as err:
        # pypcd4 reports a bad header as a multi-line validation error; its first line says enough
        first_line = (str(err).splitlines() or [type(err).__name__])[0]
        raise DataFormatError(path, f"not a readable PCD file ({first_line})") from None
    names = list(cloud.fields)
    return _named_xyz(path, names, lambda axis: cloud.pc_data[axis])


_READERS = {".npy": _read_npy, ".ply": _read_ply, ".pcd": _read_pcd, ".bin": _read_bin}


def read_point_file(path: PathLike) -> np.ndarray:
    """(N, 3) float32 x, y, z of a .npy, .ply, .pcd or KITTI .bin file, N >= 1, every value finite."""
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise DataFormatError(path, f"unknown point-cloud format {path.suffix or '(no suffix)'!r}; "
                                    f"expected one of {', '.join(POINT_SUFFIXES)}")
    require_file(path)
    points = np.ascontiguousarray(reader(path), dtype=np.float32)
    if len(points) == 0:
        raise DataFormatError(path, "holds no points")
    check_finite(path, points, "coordinate")
    far = coordinate_problems("the cloud", points)
    if far:
        raise DataFormatError(path, far[0])
    return points


def write_ply(path: PathLike, points: np.ndarray, properties: Mapping[str, np.ndarray] | None = None,
              colours: np.ndarray | None = None) -> None:
    """Binary PLY of `points` (N, 3) with per-vertex float32 `properties` and optional uint8 RGB
    `colours` (N, 3), written atomically (a failure leaves no file)."""
    from plyfile import PlyData, PlyElement

    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], **(properties or {})}
    dtype = [(name, "f4") for name in columns]
    if colours is not None:
        dtype += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertex = np.empty(len(points), dtype=dtype)
    for name, values in columns.items():
        vertex[name] = values
    if colours is not None:
        for i, name in enumerate(("red", "green", "blue")):
            vertex[name] = colours[:, i]
    buffer = io.BytesIO()
    PlyData([PlyElement.describe(vertex, "vertex")]).write(buffer)
    write_atomic(path, buffer.getvalue())
