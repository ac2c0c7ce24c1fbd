"""PairStore: reads a schema-v1 pair file; lazy, picklable, safe across DataLoader worker processes."""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from egoflow.data_prep.errors import DataFormatError, hdf5_lock_problem
from egoflow.base.input_files import file_problem
from egoflow.data_prep.store.schema import (
    OPTIONAL_DATASETS,
    PAIRS_GROUP,
    REQUIRED_DATASETS,
    CAMERA_PAIR_ATTRS,
    REQUIRED_PAIR_ATTRS,
    SCHEMA,
    SCHEMA_VERSION,
    PairRecord,
    array_problems,
    attr_value,
)


def open_hdf5(path: str | os.PathLike) -> h5py.File:
    """Open any HDF5 file read-only; one-line `DataFormatError` if it is missing or not HDF5."""
    path = Path(path)
    if path.is_dir():
        raise DataFormatError(path, "is a folder, not an HDF5 file")
    problem = file_problem(path)
    if problem:
        raise DataFormatError(path, problem)
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise DataFormatError(path, hdf5_lock_problem(exc) or f"not a readable HDF5 file ({exc})") from None


def open_pair_file(path: str | os.PathLike) -> h5py.File:
    """Open read-only and check schema and version; one-line `DataFormatError` otherwise."""
    path = Path(path)
    f = open_hdf5(path)
    schema, version = attr_value(f.attrs.get("schema")), attr_value(f.attrs.get("schema_version"))
    if schema != SCHEMA:
        f.close()
        raise DataFormatError(path, f"schema is {schema!r}, expected {SCHEMA!r} (not an egoflow pair file)")
    if version != SCHEMA_VERSION:
        f.close()
        raise DataFormatError(path, f"schema_version is {version!r}; this egoflow reads version {SCHEMA_VERSION}")
    if not isinstance(f.get(PAIRS_GROUP), h5py.Group):
        f.close()
        raise DataFormatError(path, f"no /{PAIRS_GROUP} group")
    return f


class PairStore:
    """Read-only access to the pairs of one file, by id (``store["0000123"]``) or position (``store[0]``).

    The file is opened on first access and re-opened in a new process: a forked or
    unpickled copy (one per DataLoader worker) never shares its parent's HDF5 handle.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        with open_pair_file(self.path) as f:
            self.attrs: dict = {key: attr_value(value) for key, value in f.attrs.items()}
            self.ids: list[str] = sorted(f[PAIRS_GROUP].keys())
        self._id_set = frozenset(self.ids)
        self._file: h5py.File | None = None
        self._pid: int | None = None

    def _handle(self) -> h5py.File:
        if self._file is None or self._pid != os.getpid():
            self._file = open_pair_file(self.path)
            self._pid = os.getpid()
        return self._file

    def __len__(self) -> int:
        return len(self.ids)

    def __iter__(self):
        return iter(self.ids)

    def __contains__(self, pair_id: str) -> bool:
        return pair_id in self._id_set

    def has_flow(self, pair_id: str) -> bool:
        """Whether the pair is labelled (stores ``flow``), without reading its arrays."""
        group = self._handle()[PAIRS_GROUP].get(pair_id)
        return isinstance(group, h5py.Group) and "flow" in group

    def __getitem__(self, key: str | int) -> PairRecord:
        pair_id = self.ids[key] if isinstance(key, (int, np.integer)) else key
        group = self._handle()[PAIRS_GROUP].get(pair_id)
        if not isinstance(group, h5py.Group):
            raise KeyError(f"{self.path}: no pair {pair_id!r}")
        missing = [name for name in REQUIRED_DATASETS if name not in group]
        missing += ["flow (or pc2)"] if "flow" not in group and "pc2" not in group else []
        missing += [name for name in REQUIRED_PAIR_ATTRS if name not in group.attrs]
        if missing:
            raise DataFormatError(self.path, f"pair {pair_id!r} lacks {', '.join(missing)}")
        try:
            arrays = self._arrays(group)
        except OSError as exc:  # e.g. a corrupt chunk or a compression filter this HDF5 lacks
            raise DataFormatError(self.path, f"pair {pair_id!r} cannot be read ({exc})") from None
        # the checks of `prep check`, so no command scores, trains on or predicts a pair it would report
        problems = array_problems(**arrays)
        if (arrays["proj"] is None) != (arrays["image_size"] is None):
            problems.append("proj and image_size are stored together or not at all")
        if problems:
            more = f" (+{len(problems) - 3} more)" if len(problems) > 3 else ""
            raise DataFormatError(self.path, f"pair {pair_id}: {'; '.join(problems[:3])}{more} "
                                             f"(`egoflow prep check {self.path}` lists every problem)")
        extra = set(REQUIRED_PAIR_ATTRS + CAMERA_PAIR_ATTRS)
        camera = arrays["proj"] is not None
        return PairRecord(
            pair_id=pair_id, pc1=arrays["pc1"], flow=arrays["flow"], source=attr_value(group.attrs["source"]),
            proj=arrays["proj"] if camera else None,
            image_size=tuple(int(v) for v in arrays["image_size"]) if camera else None,
            pc2=arrays["pc2"], pose=arrays["pose"], masks=arrays["masks"],
            attrs={name: attr_value(v) for name, v in group.attrs.items() if name not in extra},
        )

    @staticmethod
    def _arrays(group: h5py.Group) -> dict:
        """A pair's arrays as stored (None: absent), the keywords of :func:`array_problems`."""
        known = set(REQUIRED_DATASETS + OPTIONAL_DATASETS)
        read = lambda name: np.asarray(group[name][()]) if name in group else None  # noqa: E731
        attr = lambda name: np.asarray(group.attrs[name]) if name in group.attrs else None  # noqa: E731
        return {"pc1": read("pc1"), "flow": read("flow"), "pc2": read("pc2"), "pose": read("pose"),
                "proj": attr("proj"), "image_size": attr("image_size"),
                "masks": {name: read(name) for name in group if name not in known}}

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file = None

    def __enter__(self) -> PairStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_file"] = None  # an h5py handle cannot be pickled; each worker opens its own
        state["_pid"] = None
        return state

    def __del__(self) -> None:
        # Only close a handle this process opened (a forked child's copy belongs to the parent).
        if getattr(self, "_file", None) is not None and self._pid == os.getpid():
            self._file.close()
