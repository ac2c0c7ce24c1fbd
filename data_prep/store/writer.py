"""PairWriter: writes a schema-v1 pair file through a temporary file, resumable after an interruption.

Life of a file ``train.h5``:

* Everything is written to ``train.h5.partial`` beside it; ``close()`` after a clean
  ``with`` block renames it to ``train.h5`` (atomic on one file system).
* Each pair is written under ``/incomplete/<id>`` and moved to ``/pairs/<id>`` only when all
  of it is written, then the file is flushed: ``/pairs`` holds only finished pairs.
* An exception inside the ``with`` block closes the partial file and leaves it there; the
  final file is not produced.
* A rerun (``overwrite=False``) resumes: it reopens ``train.h5.partial`` (or, when only a
  finished ``train.h5`` exists, reads its pair names, and renames it to ``train.h5.partial`` and
  reopens that only when a pair is to be added: a rerun with nothing to add leaves it untouched), drops
  ``/incomplete``, and treats the finished pairs as done: ``pair_id in writer`` is True for
  them and ``write`` skips them. The file attributes (dataset, split, extra options) must match
  the earlier run's, so a rerun with other settings cannot mix data; it needs ``overwrite=True``,
  which starts a fresh temporary file; the finished file is replaced only when the new one is
  complete.

A process killed hard (SIGKILL, power loss) may leave an HDF5 file that no longer opens; the
rerun then says so and asks for ``overwrite``.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from egoflow.data_prep.errors import DataFormatError, hdf5_lock_problem
from egoflow.data_prep.store.compression import DEFAULT_COMPRESSION, Compression
from egoflow.data_prep.store.schema import (
    FRAME,
    INCOMPLETE_GROUP,
    MATRIX_DTYPE,
    PAIRS_GROUP,
    POINT_DTYPE,
    SCHEMA,
    SCHEMA_VERSION,
    PairRecord,
    attr_value,
    record_problems,
)


def partial_path(path: str | os.PathLike) -> Path:
    """The temporary file beside `path` that a writer fills before renaming it into place."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def file_attributes(*, dataset: str, split: str, **file_attrs) -> dict:
    """The file attributes a writer records (all but ``created_by``), which a resume must match."""
    return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "dataset": dataset, "split": split,
            "frame": FRAME, **file_attrs}


def mismatched_attr(stored, attrs: dict) -> tuple[str, object, object] | None:
    """The first attribute (key, stored value, this run's value) in which a file's ``stored`` attributes
    differ from ``attrs``; None when they agree (``created_by`` aside)."""
    for key in sorted((set(attrs) | set(stored)) - {"created_by"}):
        old, value = attr_value(stored.get(key)), attr_value(attrs.get(key))
        if old != value:
            return key, old, value
    return None


class PairWriter:
    """Context manager writing `PairRecord`s into one schema-v1 file (see the module docstring)."""

    def __init__(self, path: str | os.PathLike, *, dataset: str, split: str, created_by: str,
                 overwrite: bool = False, compression: Compression = DEFAULT_COMPRESSION, **file_attrs):
        self.path = Path(path)
        self.partial = partial_path(self.path)
        self.compression = compression
        self.bytes_written = 0
        self.pairs_written = 0
        self._skipped: set[str] = set()
        self._written: set[str] = set()
        self._attrs = file_attributes(dataset=dataset, split=split, **file_attrs)
        self._created_by = created_by
        self._file: h5py.File | None = None
        self._closed = False
        if overwrite:
            # the finished file stays until close() renames the new one over it: a failed run loses nothing
            self.partial.unlink(missing_ok=True)
        elif self.path.exists() and self.partial.exists():
            raise DataFormatError(self.path, f"both it and {self.partial.name} exist; keep one, or overwrite")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # a finished file is only read until a pair is to be added to it
        self._finished = self.path.exists() and not overwrite
        if self._finished:
            self._existing = self._finished_pairs()
        else:
            self._file = self._open(self._attrs, created_by)
            self._existing = set(self._file[PAIRS_GROUP].keys())

    def _finished_pairs(self) -> set[str]:
        try:
            f = h5py.File(self.path, "r")
        except OSError as exc:
            raise DataFormatError(self.path, hdf5_lock_problem(exc) or f"cannot read ({exc}); rerun with "
                                                                       "overwrite") from exc
        with f:
            differs = mismatched_attr(f.attrs, self._attrs)
            if differs is not None:
                key, old, value = differs
                raise DataFormatError(self.path, f"holds another data set ({key}={old!r}, this run {value!r}); "
                                                 "rerun with overwrite to replace it")
            if PAIRS_GROUP not in f:
                raise DataFormatError(self.path, f"no /{PAIRS_GROUP} group; rerun with overwrite")
            return set(f[PAIRS_GROUP].keys())

    def _reopen_finished(self) -> None:
        """The finished file becomes the partial one again, to take more pairs."""
        os.replace(self.path, self.partial)
        try:
            self._file = self._open(self._attrs, self._created_by)
        except DataFormatError as exc:
            os.replace(self.partial, self.path)  # leave the finished file as it was
            raise DataFormatError(self.path, exc.problem) from None

    def _open(self, attrs: dict, created_by: str) -> h5py.File:
        if not self.partial.exists():
            f = h5py.File(self.partial, "w")
            f.attrs.update(attrs)
            f.attrs["created_by"] = created_by
            f.create_group(PAIRS_GROUP)
            return f
        try:
            f = h5py.File(self.partial, "a")
        except OSError as exc:
            raise DataFormatError(self.partial, f"cannot reopen to resume ({exc}); rerun with overwrite") from exc
        try:
            differs = mismatched_attr(f.attrs, attrs)
            if differs is not None:
                key, old, value = differs
                raise DataFormatError(self.partial, f"earlier run has {key}={old!r}, this run {value!r}; "
                                                    "rerun with overwrite to start afresh")
            if PAIRS_GROUP not in f:
                raise DataFormatError(self.partial, f"no /{PAIRS_GROUP} group; rerun with overwrite")
        except DataFormatError:
            f.close()
            raise
        if INCOMPLETE_GROUP in f:
            del f[INCOMPLETE_GROUP]  # half-written pairs of the interrupted run
        previous = attr_value(f.attrs["created_by"])
        if previous != created_by:
            f.attrs["created_by"] = f"{created_by} (resuming: {previous})"
        return f

    def __enter__(self) -> PairWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def __contains__(self, pair_id: str) -> bool:
        """True for a pair already in the file; a finished pair of an earlier run counts as skipped."""
        if pair_id in self._existing:
            self._skipped.add(pair_id)
            return True
        return pair_id in self._written

    @property
    def pairs_skipped_existing(self) -> int:
        """Pairs of an earlier run that this run skipped (asked about with ``in`` or passed to ``write``)."""
        return len(self._skipped)

    def write(self, record: PairRecord) -> None:
        """Validate and append one pair; a finished pair of an earlier run is skipped, a repeat is an error."""
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")
        if record.pair_id in self._existing:
            self._skipped.add(record.pair_id)
            return
        if record.pair_id in self._written:
            raise ValueError(f"{self.path}: pair {record.pair_id!r} written twice")
        record = _cast(record)
        problems = record_problems(record)
        if problems:
            raise ValueError(f"{self.path}: pair {record.pair_id!r}: " + "; ".join(problems))
        if self._file is None:
            self._reopen_finished()
        staging = self._file.require_group(INCOMPLETE_GROUP)
        if record.pair_id in staging:  # left by a failed earlier attempt in this run
            del staging[record.pair_id]
        group = staging.create_group(record.pair_id)
        datasets = [group.create_dataset(name, data=array, **self.compression.dataset_options(array.shape))
                    for name, array in self._point_arrays(record)]
        if record.pose is not None:
            datasets.append(group.create_dataset("pose", data=record.pose))
        group.attrs["source"] = record.source
        if record.proj is not None:
            group.attrs["proj"] = record.proj
            group.attrs["image_size"] = np.asarray(record.image_size, dtype=np.int64)
        for name, value in record.attrs.items():
            group.attrs[name] = value
        self._file.move(f"{INCOMPLETE_GROUP}/{record.pair_id}", f"{PAIRS_GROUP}/{record.pair_id}")
        self._file.flush()
        self.bytes_written += sum(ds.id.get_storage_size() for ds in datasets)
        self.pairs_written += 1
        self._written.add(record.pair_id)

    @staticmethod
    def _point_arrays(record: PairRecord):
        yield "pc1", record.pc1
        if record.flow is not None:
            yield "flow", record.flow
        if record.pc2 is not None:
            yield "pc2", record.pc2
        yield from record.masks.items()

    def close(self) -> None:
        """Finish: close the file and rename the temporary file into place."""
        self._closed = True
        if self._file is None:  # closed already, or a finished file with nothing added
            return
        if INCOMPLETE_GROUP in self._file:
            del self._file[INCOMPLETE_GROUP]
        self._file.close()
        self._file = None
        os.replace(self.partial, self.path)

    def abort(self) -> None:
        """Stop without producing the final file; the temporary file stays for a resume."""
        self._closed = True
        if self._file is not None:
            self._file.close()
            self._file = None


def _cast(record: PairRecord) -> PairRecord:
    """Floating arrays in the schema's dtypes (float32 points, float64 matrices); anything else as given."""
    def cast(array, dtype):
        array = np.asarray(array)
        return array.astype(dtype, copy=False) if np.issubdtype(array.dtype, np.floating) else array

    return PairRecord(
        pair_id=record.pair_id,
        pc1=cast(record.pc1, POINT_DTYPE),
        flow=None if record.flow is None else cast(record.flow, POINT_DTYPE),
        source=record.source,
        proj=None if record.proj is None else cast(record.proj, MATRIX_DTYPE),
        image_size=record.image_size,
        pc2=None if record.pc2 is None else cast(record.pc2, POINT_DTYPE),
        pose=None if record.pose is None else cast(record.pose, MATRIX_DTYPE),
        masks={name: np.asarray(mask) for name, mask in record.masks.items()},
        attrs=dict(record.attrs),
    )
