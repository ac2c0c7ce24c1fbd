"""The one error type every reader and converter raises for bad input, and the wording of a locked HDF5 file."""

from __future__ import annotations

import os

from egoflow.base.errors import EgoflowError


class DataFormatError(EgoflowError, ValueError):
    """Bad or missing input file. ``str(err)`` is one line: ``<path>: <problem>``."""

    def __init__(self, path: str | os.PathLike | None, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)

    def __reduce__(self):
        # The default rebuilds from ``args`` (the one message), which __init__ cannot take: without
        # this the error could not cross from a worker process to the main process.
        return type(self), (self.path, self.problem)


def hdf5_lock_problem(exc: OSError) -> str | None:
    """The problem to name when h5py could not open a file because another process holds it open for
    writing (HDF5's file lock), else None: the file itself is fine, so neither "not HDF5" nor --overwrite
    (which would pull it from under the writer) is the advice."""
    if "unable to lock file" not in str(exc):
        return None
    return "is open for writing in another process (HDF5 file lock); wait until that command ends"
