"""The output files of one prep command (``train.h5`` + ``val.h5``, or ``training.h5``) as one transaction.

Every ``prep`` command writes its pair files inside an :class:`OutputSet`:

* Before any work, every file of the set is checked together, so a refused command changes nothing: the
  folder must take new files (a real probe), and without ``overwrite`` a file may be continued only when
  its attributes (the source, such as ROOT, and every setting that changes the data) equal this run's.
  A ``.partial`` with other attributes is refused naming the attribute; a finished file with other ones
  holds another data set and needs ``overwrite``; a finished file beside its own ``.partial`` is refused.
* With ``overwrite`` the earlier files (finished and ``.partial``) are moved into a folder
  ``OUT/.replaced-XXXXXXXX`` with a name unique to this run; they are deleted once every file of the set
  is written, and put back, all together, when the run fails or is interrupted (this run's files are
  removed first), so a new ``train.h5`` never stands beside an old ``val.h5``.
* Without ``overwrite``, a failed run removes the files it started afresh and keeps the ``.partial``
  files it continued; an interrupted run keeps every ``.partial`` for the same command to continue.
* Ctrl-C leaves as :class:`OutputInterrupted`, whose ``outcome`` says in one sentence what was kept.

A run killed outright leaves its ``.replaced-*`` folder; :attr:`OutputSet.stale` lists such folders of
other runs, which are never deleted here.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import h5py

from egoflow.data_prep.errors import DataFormatError, hdf5_lock_problem
from egoflow.data_prep.io.files import probe_writable
from egoflow.data_prep.store.writer import mismatched_attr, partial_path

SET_ASIDE_PREFIX = ".replaced-"


class OutputInterrupted(KeyboardInterrupt):
    """Ctrl-C while an :class:`OutputSet` was being written; ``outcome`` says what the folder holds now."""

    def __init__(self, outcome: str):
        super().__init__(outcome)
        self.outcome = outcome


class OutputSet:
    """``with OutputSet({path: attrs}, overwrite=...): write each file`` (see the module docstring).

    ``attrs`` of a path: :func:`egoflow.data_prep.store.writer.file_attributes` as its writer records them.
    ``resume_finished``: a finished file of the same data set is continued (False: refused without
    ``overwrite``). The checks run in the constructor, before anything is touched. ``notice(line)`` is
    told of the set-aside folders of other runs (:attr:`stale`)."""

    def __init__(self, files: dict[Path, dict], *, overwrite: bool, resume_finished: bool = True,
                 notice: Callable[[str], None] | None = None):
        self.files = {Path(path): attrs for path, attrs in files.items()}
        self.overwrite = overwrite
        self.resume_finished = resume_finished
        self.notice = notice
        self.kept: Path | None = None              # this run's set-aside folder
        self._moved: dict[Path, Path] = {}         # earlier file -> where it waits
        self._before: set[Path] = set()            # files of the set (finished or partial) there before
        self._continued: set[Path] = set()         # outputs with a finished or partial file there before
        self._made: list[Path] = []                # folders this run created, innermost first
        self.check()

    @property
    def folders(self) -> list[Path]:
        return sorted({path.parent for path in self.files})

    def _all_paths(self) -> list[Path]:
        return [p for path in self.files for p in (path, partial_path(path))]

    @property
    def stale(self) -> list[Path]:
        """Set-aside folders in the output folders that this run did not make (left by killed runs)."""
        return sorted(entry for folder in self.folders if folder.is_dir()
                      for entry in folder.glob(SET_ASIDE_PREFIX + "*") if entry.is_dir() and entry != self.kept)

    def check(self) -> None:
        """Refuse, before anything is written, a set this run must not write or continue."""
        for folder in self.folders:
            existing = next(f for f in (folder, *folder.parents) if f.exists())
            if not existing.is_dir():
                raise DataFormatError(existing, "exists and is not a folder (--out takes a folder)")
            problem = probe_writable(existing)
            if problem is not None:
                raise DataFormatError(existing, f"cannot write there ({problem.strerror or problem})")
        if self.overwrite:
            return
        for path, attrs in self.files.items():
            partial = partial_path(path)
            if path.exists() and partial.exists():
                raise DataFormatError(path, f"both it and {partial.name} exist; keep one, or pass --overwrite")
            if partial.exists():
                self._compare(partial, attrs, finished=False)
            elif path.exists():
                if not self.resume_finished:
                    raise DataFormatError(path, "output file exists; pass --overwrite to replace it")
                self._compare(path, attrs, finished=True)

    @staticmethod
    def _compare(path: Path, attrs: dict, *, finished: bool) -> None:
        try:
            with h5py.File(path, "r") as f:
                differs = mismatched_attr(f.attrs, attrs)
        except OSError as exc:
            raise DataFormatError(path, hdf5_lock_problem(exc) or f"cannot be read to continue it ({exc}); pass "
                                                               "--overwrite to start afresh") from exc
        if differs is None:
            return
        key, old, value = differs
        if finished:
            raise DataFormatError(path, f"holds another data set ({key}={old!r}, this run {value!r}); pass "
                                        "--overwrite to replace it")
        raise DataFormatError(path, f"earlier run has {key}={old!r}, this run {value!r}; pass --overwrite to "
                                    "start afresh")

    def __enter__(self) -> OutputSet:
        for stale in self.stale if self.notice is not None else ():
            self.notice(f"{stale}: left by an earlier run that was killed while replacing its files (the files "
                        "it replaced); kept: delete it once you do not need it")
        for folder in self.folders:
            self._made += [f for f in (folder, *folder.parents) if not f.exists() and f not in self._made]
            folder.mkdir(parents=True, exist_ok=True)
        self._before = {p for p in self._all_paths() if p.exists()}
        self._continued = {path for path in self.files if path.exists() or partial_path(path).exists()}
        if self.overwrite and self._before:
            try:
                for path in sorted(self._before):
                    if self.kept is None:
                        self.kept = Path(tempfile.mkdtemp(prefix=SET_ASIDE_PREFIX, dir=path.parent))
                    self._moved[path] = path.replace(self.kept / path.name)
            except BaseException:
                self._put_back()
                self._remove_made_folders()
                raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            if self.kept is not None:
                shutil.rmtree(self.kept)
            return
        # GeneratorExit: a converter that yields per split was closed early by its caller, as by Ctrl-C
        interrupted = issubclass(exc_type, (KeyboardInterrupt, GeneratorExit))
        if self.overwrite:  # the set as it was: this run's files go, the earlier ones come back
            for path in self._all_paths():
                path.unlink(missing_ok=True)
            self._put_back()
        elif not interrupted:  # bad input: the files this run started go, the continued ones stay
            # (a finished file that took more pairs is a .partial now: it stays, for a rerun to finish)
            for path in set(self.files) - self._continued:
                path.unlink(missing_ok=True)
                partial_path(path).unlink(missing_ok=True)
        self._remove_made_folders()
        if issubclass(exc_type, KeyboardInterrupt) and not isinstance(exc, OutputInterrupted):
            raise OutputInterrupted(self.outcome()) from exc

    def outcome(self) -> str:
        """What the output folders hold after a failed or interrupted run, in one sentence."""
        where = ", ".join(map(str, self.folders))
        if self.overwrite:
            if self._moved:
                return (f"the earlier {', '.join(p.name for p in self._moved)} in {where} were put back; "
                        "nothing of this run was kept")
            return f"nothing of this run was kept in {where}"
        partials = [str(partial_path(p)) for p in self.files if partial_path(p).exists()]
        if partials:
            return f"the finished pairs are kept in {', '.join(partials)}; rerun the same command to continue"
        return f"nothing was written to {where}"

    def _put_back(self) -> None:
        for path, kept in self._moved.items():
            if kept.exists():
                kept.replace(path)
        if self.kept is not None and self.kept.is_dir() and not any(self.kept.iterdir()):
            self.kept.rmdir()

    def _remove_made_folders(self) -> None:
        for folder in self._made:  # innermost first, and only if nothing else appeared in them
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
