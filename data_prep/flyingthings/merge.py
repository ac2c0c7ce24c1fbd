"""Shard files -> one split file: ``--shard K/N`` runs write ``OUT/<split>.shard-K-of-N.h5``; a later
run without ``--shard`` on the folder holding them copies their pairs instead of recomputing them
(and computes any that no shard holds), then writes the usual ``OUT/<split>.h5``.
"""

from __future__ import annotations

import re
from pathlib import Path

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.store.reader import PairStore

_SHARD_NAME = re.compile(r"^(?P<split>\w+)\.shard-(?P<k>\d+)-of-(?P<n>\d+)\.h5$")
# File attributes that may differ between a shard and the merged file.
_PER_FILE = {"shard", "created_by"}


def shard_files(out_dir: Path, split: str) -> list[Path]:
    """The finished shard files of a split in ``out_dir``, in shard order."""
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        return []
    found = [(int(m["n"]), int(m["k"]), out_dir / name) for name in sorted(p.name for p in out_dir.iterdir())
             if (m := _SHARD_NAME.match(name)) and m["split"] == split]
    return [path for _, _, path in sorted(found)]


def open_shards(paths: list[Path], attrs: dict) -> list[PairStore]:
    """Readers of the shard files, refusing one made with other settings than ``attrs``."""
    stores = []
    for path in paths:
        store = PairStore(path)
        for key, value in attrs.items():
            if key not in _PER_FILE and store.attrs.get(key) != value:
                store.close()
                raise DataFormatError(path, f"shard was made with {key}={store.attrs.get(key)!r}, this run has "
                                            f"{value!r}; rerun it with the same settings or remove it")
        stores.append(store)
    return stores
