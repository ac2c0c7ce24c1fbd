"""The run folder `egoflow fit` writes into, changed only by a run that gets somewhere.

A folder holds a run when it has any of :data:`RUN_ENTRIES`. ``fit`` refuses such a folder unless it
resumes the run the folder holds (``--resume OUT/checkpoints/...``) or replaces it (``--overwrite``).
While training, :class:`RunFolder` keeps what was there:

* ``--overwrite``: the old run's entries are moved into ``OUT/.replaced-run-XXXXXXXX/``, a folder whose
  name is unique to this run (``tempfile.mkdtemp``);
* ``--resume``: ``config.yaml``, ``logs/`` and ``tensorboard/`` are copied there (the checkpoints are
  Lightning's to continue).

:meth:`RunFolder.check` refuses, before anything is touched, a folder this run could not finish in:
every folder it will create files in or move (``OUT``, ``checkpoints/``, ``logs/``, ``tensorboard/``) is
probed by creating a file there, and the files a resume appends to by opening them for appending.

A run that fails (an error, Ctrl-C, no training step) before it saved a checkpoint leaves the folder as
it was: its own entries are removed and the kept ones put back; a folder it created is removed. Once
it saved a checkpoint it is a run of its own that ``--resume`` can continue, so it is kept and the
replaced run is gone. A run killed outright leaves the replaced run in its ``.replaced-run-*`` folder;
such a folder of another run is only reported (:attr:`RunFolder.stale`), never deleted.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Optional

from egoflow.base.errors import EgoflowError
from egoflow.data_prep.io.files import probe_writable

RUN_ENTRIES = ("config.yaml", "checkpoints", "logs", "tensorboard")
SET_ASIDE_PREFIX = ".replaced-run-"
# what --resume continues in place (Lightning appends to the CSV log, so it is copied, not moved)
_COPIED_ON_RESUME = ("config.yaml", "logs", "tensorboard")


class RunFolderError(EgoflowError, ValueError):
    """``--out`` cannot take this run: it is a file, it holds another run, or it cannot be written."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; ``outcome`` says what the run folder holds now (after "interrupted")."""

    def __init__(self, outcome: str):
        super().__init__(outcome)
        self.outcome = outcome


def held_entries(path: Path) -> list[str]:
    """The entries of a run that ``path`` holds (none: no run there)."""
    return [name for name in RUN_ENTRIES if (path / name).exists()]


def _inside(path: Path, folder: Path) -> bool:
    return folder.resolve() in path.resolve().parents


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


class RunFolder:
    """``with RunFolder(out, resume, overwrite): train`` (after :meth:`check`, before any work)."""

    def __init__(self, path: Path, resume: Optional[Path] = None, overwrite: bool = False, resumable: bool = True):
        self.path, self.resume, self.overwrite = Path(path), resume, overwrite
        self.resumable = resumable  # whether the command has --resume to offer
        self.kept: Optional[Path] = None   # this run's set-aside folder, once made
        self._made: Optional[Path] = None   # the outermost folder this run created
        self._held: list[str] = []
        self._before: dict[str, tuple[int, int]] = {}

    def check(self) -> None:
        """Refuse, before anything is read or written, an ``--out`` this run must not write into."""
        out = self.path
        for folder in (out, *out.parents):
            if folder.exists() and not folder.is_dir():
                raise RunFolderError(f"{folder}: exists and is not a folder (--out takes a run folder)")
        held = held_entries(out) if out.is_dir() else []
        if held and not self.overwrite:
            self._check_continues(held)
        self._check_writable(held)

    def _check_continues(self, held: list[str]) -> None:
        out = self.path
        if self.resume is None:
            resume = f"continue it with --resume {out / 'checkpoints' / 'last.ckpt'}, " if self.resumable else ""
            raise RunFolderError(f"{out}: holds another run ({', '.join(held)}); {resume}replace it with "
                                 "--overwrite, or choose another --out")
        if not _inside(self.resume, out):
            raise RunFolderError(f"{out}: holds another run than the one {self.resume} belongs to; resume into "
                                 "an empty --out, or replace that run with --overwrite")

    def _check_writable(self, held: list[str]) -> None:
        """Probe every place this run writes (or moves) before it touches any of them."""
        existing = next(f for f in (self.path, *self.path.parents) if f.exists())
        folders = [existing] + [self.path / name for name in held if (self.path / name).is_dir()]
        for folder in folders:
            problem = probe_writable(folder)
            if problem is not None:
                raise RunFolderError(f"{folder}: cannot write there ({problem.strerror or problem}); nothing was "
                                     "changed")
        if held and not self.overwrite:  # a resume appends to its logs
            for path in sorted(p for name in _COPIED_ON_RESUME[1:] for p in (self.path / name).rglob("*")
                               if p.is_file()):
                try:
                    with open(path, "ab"):
                        pass
                except OSError as err:
                    raise RunFolderError(f"{path}: cannot write to it ({err.strerror or err}); nothing was "
                                         "changed") from None

    @property
    def stale(self) -> list[Path]:
        """Set-aside folders in the run folder that this run did not make (left by runs killed outright)."""
        if not self.path.is_dir():
            return []
        return sorted(p for p in self.path.glob(SET_ASIDE_PREFIX + "*") if p.is_dir() and p != self.kept)

    def _checkpoints(self) -> dict[str, tuple[int, int]]:
        folder = self.path / "checkpoints"
        if not folder.is_dir():
            return {}
        return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir() if p.is_file()}

    def __enter__(self) -> RunFolder:
        missing = [f for f in (self.path, *self.path.parents) if not f.exists()]
        self._made = missing[-1] if missing else None
        self.path.mkdir(parents=True, exist_ok=True)
        self._held = held_entries(self.path)
        try:
            if self._held:
                self.kept = Path(tempfile.mkdtemp(prefix=SET_ASIDE_PREFIX, dir=self.path))
            if self._held and self.overwrite:
                for name in self._held:
                    os.replace(self.path / name, self.kept / name)
            elif self._held:  # resuming in place
                for name in _COPIED_ON_RESUME:
                    source = self.path / name
                    if source.is_dir():
                        shutil.copytree(source, self.kept / name, symlinks=True)
                    elif source.exists():
                        shutil.copy2(source, self.kept / name)
        except BaseException:  # the folder as it was: what was moved goes back, the copies go
            if self.overwrite:
                self._restore_kept()
            else:
                self._discard_kept()
            raise
        self._before = self._checkpoints()
        return self

    def _restore_kept(self) -> None:
        if self.kept is not None and self.kept.exists():
            for entry in self.kept.iterdir():
                os.replace(entry, self.path / entry.name)
            self.kept.rmdir()

    def _discard_kept(self) -> None:
        if self.kept is not None and self.kept.exists():
            shutil.rmtree(self.kept)

    def saved_a_checkpoint(self) -> bool:
        return self._checkpoints() != self._before and bool(self._checkpoints())

    def __exit__(self, exc_type, exc, tb) -> None:
        saved = self.saved_a_checkpoint()
        if exc_type is not None and not saved:
            self._put_back()
        else:
            self._discard_kept()
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt) and not isinstance(exc, RunInterrupted):
            raise RunInterrupted(self._outcome(saved)) from exc

    def _outcome(self, saved: bool) -> str:
        last = self.path / "checkpoints" / "last.ckpt"
        if saved and last.is_file():
            return f"continue from the run's last checkpoint with --resume {last}"
        if saved:
            return f"the run's checkpoints are in {self.path / 'checkpoints'}"
        if self._held:
            replaced = "the run that was in it is back in place" if self.overwrite else "the run in it is as it was"
            return f"before the first checkpoint: nothing was saved; {replaced}"
        return "before the first checkpoint: nothing was saved"

    def _put_back(self) -> None:
        resumed = self._held and not self.overwrite
        for name in _COPIED_ON_RESUME if resumed else RUN_ENTRIES:
            _remove(self.path / name)
        self._restore_kept()
        if self._made is not None:
            # only folders this run made, and only if nothing else appeared in them meanwhile
            for folder in (self.path, *self.path.parents):
                try:
                    folder.rmdir()
                except OSError:
                    break
                if folder == self._made:
                    break
