"""The one error type every reader and converter raises for bad input."""

from __future__ import annotations

import os

from egoflow_base.errors import EgoflowError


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
