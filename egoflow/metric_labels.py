"""The metrics every report prints, in the paper's order, with their table headers.

Kept free of torch (unlike :mod:`egoflow.metrics`, which re-exports it) so that the CLI can build a
table header without paying torch's start-up.
"""

from __future__ import annotations

# key in metrics.json / per_pair.csv -> header with its unit
METRIC_LABELS = {
    "EPE3D": "EPE3D [m]",
    "Acc3D_strict": "Acc3DS",
    "Acc3D_relax": "Acc3DR",
    "Outliers3D": "Outliers3D",
    "EPE2D": "EPE2D [px]",
    "Acc2D": "Acc2D",
    "ROE": "ROE [deg]",
    "RLE": "RLE [m]",
}
