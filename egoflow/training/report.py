"""Collect the `metrics.json` of several evaluation folders into one Markdown table and one histogram.

``python -m egoflow.training.report RUNS_DIR`` reads RUNS_DIR/*/test/metrics.json (trained runs) and
RUNS_DIR/*/metrics.json (baselines), writes RUNS_DIR/table.md and RUNS_DIR/epe3d_histograms.png.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from egoflow.training.evaluate import METRIC_ORDER, EvaluationResult, plot_error_histogram


def _load(folder: Path, name: str) -> EvaluationResult | None:
    metrics = folder / "metrics.json"
    if not metrics.is_file():
        return None
    payload = json.loads(metrics.read_text())
    with open(folder / "per_pair.csv") as f:
        rows = list(csv.DictReader(f))
    # per-point errors are not stored; the histogram uses per-pair EPE3D when points are absent
    errors_file = folder / "point_errors.npy"
    errors = np.load(errors_file) if errors_file.is_file() else np.array([float(r["EPE3D"]) for r in rows])
    return EvaluationResult(name, payload["metrics"], rows, errors, payload.get("seconds_per_pair", 0.0))


def collect(root: Path) -> list[EvaluationResult]:
    results = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        result = _load(folder / "test", folder.name) or _load(folder, folder.name)
        if result is not None:
            results.append(result)
    return results


def markdown_table(results: list[EvaluationResult]) -> str:
    present = [k for k in METRIC_ORDER if any(k in r.means for r in results)]
    lines = ["| run | " + " | ".join(present) + " | s / pair |", "|---" * (len(present) + 2) + "|"]
    for r in results:
        cells = [f"{r.means[k]:.4f}" if k in r.means else "–" for k in present]
        lines.append(f"| {r.name} | " + " | ".join(cells) + f" | {r.seconds_per_pair:.3f} |")
    return "\n".join(lines) + "\n"


def main(root: Path) -> None:
    results = collect(root)
    if not results:
        raise SystemExit(f"{root}: no metrics.json found")
    table = markdown_table(results)
    (root / "table.md").write_text(table)
    plot_error_histogram(results, root / "epe3d_histograms.png")
    print(table)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
