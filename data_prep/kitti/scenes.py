"""Which KITTI Scene Flow 2015 training scenes are used: the 142 that have KITTI raw data.

Index i (0-based) is kept iff line i of the devkit's ``mapping/train_mapping.txt`` is non-empty
(the evaluation protocol of HPLFlowNet and the paper). The list below is that fact of the dataset,
derived from a public copy of the devkit file (200 lines, 142 non-empty; line 10 is
``2011_09_26 2011_09_26_drive_0009_sync 0000000384``, the devkit readme's example; line 199,
the last, ``2011_10_03 2011_10_03_drive_0047_sync 0000000556``), so that no devkit is needed.
It is not copied from any reference implementation; ``--mapping`` derives it from the file.
"""

from __future__ import annotations

NUM_TRAINING_SCENES = 200

# The 58 training scenes whose mapping line is empty (no raw data), as ranges for readability.
_WITHOUT_RAW_DATA = (
    [0, 1, 4, 5, 6, 82, 87]
    + list(range(99, 105))
    + list(range(133, 141))
    + list(range(151, 155))
    + [156]
    + list(range(165, 168))
    + list(range(170, 199))
)

KEPT_SCENES: tuple[int, ...] = tuple(sorted(set(range(NUM_TRAINING_SCENES)) - set(_WITHOUT_RAW_DATA)))


def scene_id(index: int) -> str:
    """The 6-digit name KITTI uses for a scene (also its group name in the HDF5 file)."""
    return f"{index:06d}"
