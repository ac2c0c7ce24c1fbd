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


def iteration_sweeps(root: Path) -> dict[str, dict[int, dict]]:
    """RUN/iters/K*/metrics.json of every run: run -> K -> payload (metrics, refinement_steps)."""
    sweeps: dict[str, dict[int, dict]] = {}
    for metrics in sorted(root.glob("*/iters/K*/metrics.json")):
        payload = json.loads(metrics.read_text())
        sweeps.setdefault(metrics.parents[2].name, {})[int(payload["iters"])] = payload
    return sweeps


def sweep_table(sweeps: dict[str, dict[int, dict]], metric: str) -> str:
    ks = sorted({k for runs in sweeps.values() for k in runs})
    lines = [f"| {metric} | " + " | ".join(f"K_i={k}" for k in ks) + " |", "|---" * (len(ks) + 1) + "|"]
    for name, runs in sweeps.items():
        cells = [f"{runs[k]['metrics'][metric]:.4f}" if k in runs and metric in runs[k]["metrics"] else "–"
                 for k in ks]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def refinement_checks(root: Path) -> str:
    """RUN/test/refinement_check.json of every run as one table."""
    rows = [(p.parents[1].name, json.loads(p.read_text())) for p in sorted(root.glob("*/test/refinement_check.json"))]
    if not rows:
        return ""
    lines = ["| run | aligned: step |t| [m] | aligned: step angle [deg] | ±0.3 m offset: fraction undone | "
             "offset left [m] |", "|---|---|---|---|---|"]
    for name, c in rows:
        lines.append(f"| {name} | {c['aligned_step_translation_m']:.4f} | {c['aligned_step_rotation_deg']:.3f} | "
                     f"{c['offset_fraction_undone']:.3f} | {c['offset_residual_m']:.4f} |")
    return "\n".join(lines) + "\n"


def plot_loss_curves(root: Path, path: Path, term: str = "train/loss_total") -> None:
    """``term`` against the step for every run of ``root`` with a ``logs/metrics.csv``, one line each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for log in sorted(root.glob("*/logs/metrics.csv")):
        with open(log) as f:
            points = [(int(r["step"]), float(r[term])) for r in csv.DictReader(f) if r.get(term)]
        if points:
            ax.plot(*zip(*points), linewidth=1.2, label=log.parents[1].name)
    ax.set_xlabel("optimiser step")
    ax.set_ylabel(f"{term} (log)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(root: Path) -> None:
    from egoflow.training.refinement import plot_residual_vs_step

    results = collect(root)
    if not results:
        raise SystemExit(f"{root}: no metrics.json found")
    table = markdown_table(results)
    (root / "table.md").write_text(table)
    plot_error_histogram(results, root / "epe3d_histograms.png")
    plot_loss_curves(root, root / "loss_curves.png")
    print(table)
    sweeps = iteration_sweeps(root)
    if sweeps:
        text = "".join(f"\n{sweep_table(sweeps, m)}" for m in ("EPE3D", "RLE", "ROE"))
        (root / "iters_table.md").write_text(text)
        print(text)
        longest = {name: runs[max(runs)]["refinement_steps"] for name, runs in sweeps.items()
                   if "refinement_steps" in runs[max(runs)]}
        if longest:
            plot_residual_vs_step(longest, root / "residual_vs_step.png")
    checks = refinement_checks(root)
    if checks:
        (root / "refinement_check.md").write_text(checks)
        print(checks)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
