"""What is wrong with a path where an input file is due: the one wording every reader and option check uses."""

from __future__ import annotations

import os
from pathlib import Path


def file_problem(path: str | os.PathLike) -> str | None:
    """None for an existing regular file; otherwise what it is instead. A FIFO, a device such as
    ``/dev/null`` or a socket exists but is no file to read (reading a FIFO would wait for a writer)."""
    path = Path(path)
    if path.is_file():
        return None
    if path.is_dir():
        return "is a folder, not a file"
    if path.exists():
        return "not a regular file"
    return "no such file"
