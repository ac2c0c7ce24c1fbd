"""Which of the scenes found in KITTI_ROOT are converted: the shipped list, a devkit mapping, or all."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.train_mapping import kept_scene_indices, read_train_mapping
from egoflow.data_prep.kitti.scenes import KEPT_SCENES, NUM_TRAINING_SCENES


@dataclass(frozen=True)
class Selection:
    found: tuple[int, ...]      # scenes present in KITTI_ROOT
    selected: tuple[int, ...]   # the ones converted, sorted
    source: str                 # where the rule came from

    def describe(self) -> str:
        return f"{len(self.selected)} of {len(self.found)} scenes ({self.source})"


def select_scenes(found: list[int], mapping: Path | None = None, all_scenes: bool = False) -> Selection:
    """Keep scene i iff line i of the mapping is non-empty (the shipped 142-scene list without --mapping).

    A mapping file must have a line for every scene found; `all_scenes` keeps every scene found.
    """
    found_t = tuple(sorted(found))
    if all_scenes:
        return Selection(found_t, found_t, "all scenes")
    if mapping is None:
        kept, source = set(KEPT_SCENES), f"the {len(KEPT_SCENES)} scenes with KITTI raw data"
    else:
        entries = read_train_mapping(mapping)
        if len(entries) <= found_t[-1]:
            raise DataFormatError(mapping, f"{len(entries)} lines, but scene {found_t[-1]:06d} needs line "
                                           f"{found_t[-1] + 1} (the devkit file has {NUM_TRAINING_SCENES})")
        kept, source = set(kept_scene_indices(entries)), f"non-empty lines of {Path(mapping).name}"
    return Selection(found_t, tuple(i for i in found_t if i in kept), source)
