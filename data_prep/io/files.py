"""File access for the readers and writers and for every module that writes output files: missing or
unreadable files as DataFormatError, atomic writes, whole-or-nothing figures, shape checks, a write probe."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from egoflow.data_prep.errors import DataFormatError

PathLike = str | os.PathLike


def require_file(path: PathLike) -> None:
    """A DataFormatError unless `path` is an existing regular file."""
    path = Path(path)
    if not path.exists():
        raise DataFormatError(path, "file not found")
    if not path.is_file():
        raise DataFormatError(path, "not a regular file")


def read_bytes(path: PathLike) -> bytes:
    """The whole file; a missing or unreadable file becomes a DataFormatError."""
    path = Path(path)
    require_file(path)
    try:
        return path.read_bytes()
    except OSError as err:
        raise DataFormatError(path, f"cannot read: {err.strerror or err}") from err


def read_text(path: PathLike) -> str:
    """The file decoded as UTF-8 (the datasets' text files are ASCII)."""
    data = read_bytes(path)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise DataFormatError(path, f"not a text file (byte {err.start} is not UTF-8)") from err


def write_atomic(path: PathLike, data: bytes) -> None:
    """Write via a temporary sibling renamed into place, so a crash never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def save_figure(fig, path: PathLike, dpi: int) -> None:
    """A matplotlib figure as a PNG, written whole or not at all (rendered in memory, then :func:`write_atomic`)."""
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    write_atomic(path, buffer.getvalue())


def check_shape(path: PathLike, shape: tuple[int, ...], expected_shape: tuple[int, int] | None) -> None:
    """Raise unless the image is ``expected_shape`` = (H, W) (None accepts any size)."""
    if expected_shape is not None and tuple(shape[:2]) != tuple(expected_shape):
        raise DataFormatError(
            path, f"size {shape[0]}x{shape[1]} (HxW), expected {expected_shape[0]}x{expected_shape[1]}"
        )


def check_finite(path: PathLike, array: np.ndarray, what: str) -> None:
    """Raise if ``array`` holds NaN or infinity, saying how many and where the first is."""
    bad = ~np.isfinite(array)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise DataFormatError(path, f"{int(bad.sum())} non-finite {what} value(s), first at index {first}")


def as_array(path: PathLike, value: object, what: str) -> np.ndarray:
    """Writers' input as a numeric array, refusing objects and strings."""
    array = np.asarray(value)
    if array.dtype.kind not in "biuf":
        raise DataFormatError(path, f"{what} must be a numeric array, got dtype {array.dtype}")
    return array


def probe_writable(folder: PathLike) -> OSError | None:
    """Why nothing can be created in ``folder`` (the OSError of a real attempt), or None when it can.

    A real probe, not ``os.access``: root passes every permission check, and a read-only mount or a
    full disk shows only when a file is made. The probe file has a unique name and is removed again."""
    import tempfile

    try:
        handle, name = tempfile.mkstemp(prefix=".egoflow-probe-", dir=folder)
    except OSError as err:
        return err
    os.close(handle)
    os.unlink(name)
    return None
