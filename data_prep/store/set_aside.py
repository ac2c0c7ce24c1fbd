"""``--overwrite`` over several output files: the earlier files wait beside the new ones until every one is
written, so bad input in a later split cannot leave the earlier output half replaced."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable


class SetAside:
    """Moves each existing path to ``.NAME.replaced``; :meth:`put_back` restores them (a failed or
    interrupted run), :meth:`discard` deletes them (a finished one)."""

    def __init__(self, paths: Iterable[Path]):
        self.kept: dict[Path, Path] = {}
        for path in paths:
            path = Path(path)
            if path.exists():
                self.kept[path] = path.with_name(f".{path.name}.replaced")
                os.replace(path, self.kept[path])

    def put_back(self) -> None:
        for path, kept in self.kept.items():
            if kept.exists():
                os.replace(kept, path)

    def discard(self) -> None:
        for kept in self.kept.values():
            kept.unlink(missing_ok=True)
