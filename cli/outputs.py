"""The one check of a command's output paths, made before any work: every command that writes calls
:func:`check_outputs` with its outputs and its inputs.

An output is refused (exit 2, naming its option) when it is one of the command's inputs, compared by file
identity (device and inode, so another spelling, a symbolic link or a hard link is the same file), when a
folder output holds an input file among the entries the command writes or replaces there, when its name is not valid
UTF-8, and when the place it goes cannot be written (exit 1: a property of the file system, not of the
option's value)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional, Sequence

import typer

from egoflow.base.errors import EgoflowError
from egoflow.data_prep.io.files import probe_writable


class OutputPathError(EgoflowError, OSError):
    """An output that cannot be written where it goes (a read-only folder or file system)."""


# the pair files a `prep` command writes into its --out folder, and their unfinished forms
PAIR_FILES = ("*.h5", "*.h5.partial")


@dataclass(frozen=True)
class Output:
    """One output of a command: its option (as click names it, e.g. ``--out``), its path, and for a folder
    the entries (glob patterns relative to it) that the command writes or replaces there."""

    option: str
    path: Path
    folder: bool = False
    entries: Sequence[str] = field(default_factory=tuple)


def shown(path: str | os.PathLike) -> str:
    """A path as text that every terminal and every UTF-8 file can take: bytes that are not UTF-8 appear
    as ``\\xNN`` escapes instead of making the print fail."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


def _utf8(path: Path) -> bool:
    try:
        os.fsencode(path).decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def _identity(path: Path) -> Optional[tuple[int, int]]:
    try:
        st = path.stat()  # follows symbolic links: a link to an input is that input
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _files_under(path: Path) -> Iterable[Path]:
    if path.is_dir():
        yield from (p for p in path.rglob("*") if not p.is_dir())
    else:
        yield path


def _nearest_existing(path: Path) -> Path:
    path = Path(os.path.abspath(path))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _can_write_in(folder: Path) -> Optional[str]:
    """None when a file can be created in ``folder``, else why not. A real probe file, not a permission
    reading: mode bits say nothing about a read-only file system, or for the superuser."""
    problem = probe_writable(folder)
    return None if problem is None else problem.strerror or str(problem)


def check_outputs(outputs: Sequence[Output], inputs: Sequence[Optional[str | os.PathLike]] = ()) -> None:
    """Refuse, before any work, outputs that would replace an input or cannot be written (module doc)."""
    files = [Path(p) for p in inputs if p is not None and not str(p).startswith("pretrained:")]
    for path in [o.path for o in outputs] + files:
        if not _utf8(path):
            option = next((o.option for o in outputs if o.path == path), None)
            raise typer.BadParameter(f"{shown(path)}: the file name is not valid UTF-8 (rename it)",
                                     param_hint=f"'{option}'" if option else None)
    # input files only: a folder input (a dataset root) is read, never replaced by a command's outputs
    identities = {_identity(path): path for path in files if path.is_file()}
    for out in outputs:
        written = [out.path / entry for pattern in out.entries for entry in
                   (p.relative_to(out.path) for p in out.path.glob(pattern))] if out.folder else [out.path]
        for target in written:
            for file in _files_under(target):
                same = identities.get(_identity(file))
                if same is not None:
                    what = "is" if file == target else f"holds {shown(file)}, which is"
                    raise typer.BadParameter(f"{shown(target)} {what} the same file as the input {shown(same)}: "
                                             "an output never replaces an input (choose another path)",
                                             param_hint=f"'{out.option}'")
    for out in outputs:
        folder = _nearest_existing(out.path if out.folder else out.path.parent)
        problem = _can_write_in(folder)
        if problem is not None:
            raise OutputPathError(f"{shown(out.path)}: cannot write there ({shown(folder)}: {problem.lower()})")
