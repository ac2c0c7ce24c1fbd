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

# Per motion class (docs/DESIGN.md "Metrics"): static points move with the true pose, dynamic ones do not;
# a pair without a pose has neither. The *_mean_sd entries are the mean of the two classes' data-set figures.
MOTION_CLASS_LABELS = {
    "EPE3D_static": "EPE3D static [m]",
    "Acc3D_relax_static": "Acc3DR static",
    "EPE3D_dynamic": "EPE3D dynamic [m]",
    "Acc3D_relax_dynamic": "Acc3DR dynamic",
    "EPE3D_mean_sd": "EPE3D mean s/d [m]",
    "Acc3D_relax_mean_sd": "Acc3DR mean s/d",
}

# every figure `egoflow test` reports, in its tables' order
EVALUATION_LABELS = METRIC_LABELS | MOTION_CLASS_LABELS
