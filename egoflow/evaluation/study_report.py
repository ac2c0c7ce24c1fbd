"""Collect the `metrics.json` of several evaluation folders into one Markdown table and one histogram.

``python -m egoflow.evaluation.study_report RUNS_DIR`` reads RUNS_DIR/*/test/metrics.json (trained runs) and
RUNS_DIR/*/metrics.json (baselines), writes RUNS_DIR/table.md and RUNS_DIR/epe3d_histograms.png, and where
the run names follow the studies' ``MODE-COLUMN[-seedN]`` rows (configs/studies/) also Table 4's grid over seeds
(RUNS_DIR/table4.md), the per-seed spread (RUNS_DIR/seeds.md) and one loss-curve panel per mode.
``python -m egoflow.evaluation.study_report --by-motion RUN/test ZERO/ [RLE|ROE|EPE3D]`` prints a model's error by the size
of the pairs' true motion (:func:`by_motion_size`).
"""

from __future__ import annotations

import csv
import json
import re
import sys
from pathlib import Path

import numpy as np

from egoflow.data_prep.io.files import save_figure, write_atomic
from egoflow.evaluation.harness import METRIC_ORDER, EvaluationResult, plot_error_histogram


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


def collect(root: Path, evaluation: str = "test") -> list[EvaluationResult]:
    """Every run of ``root`` scored in its ``evaluation`` folder (``egoflow test --out RUN/EVALUATION``), and
    every baseline folder ``root/NAME-SUFFIX`` where ``evaluation`` is ``test-SUFFIX`` (e.g. ``icp-8192`` for
    ``test-8192``; ``root/NAME`` for ``test``), named NAME."""
    suffix = evaluation[len("test"):] if evaluation.startswith("test") else None
    results = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        result = _load(folder / evaluation, folder.name)
        if result is None and suffix is not None and folder.name.endswith(suffix) and folder.name != suffix:
            result = _load(folder, folder.name.removesuffix(suffix))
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


# A study run's name: mode, Table 4 column and seed (no suffix = seed 0), e.g. hybrid-k5-conv-seed1 or
# self-total (the rows of configs/studies/); run folders named by the flat names carry a prefix, ft-self-total.
ROW_NAME = re.compile(r"^(?:ft-|cpu-)?(?P<mode>full|hybrid|self)-(?P<column>total|k1|k5|k5-conv)(?:-seed(?P<seed>\d+))?$")
TABLE4_MODES = ("full", "hybrid", "self")
TABLE4_COLUMNS = {"total": "total flow", "k1": "decomposed K=1", "k5": "decomposed K=5",
                  "k5-conv": "decomposed K=5, converging"}
SEED_SUFFIX = re.compile(r"-seed(\d+)$")


def seed_groups(results: list[EvaluationResult]) -> dict[str, dict[int, EvaluationResult]]:
    """Runs grouped by their name without the ``-seedN`` suffix: name -> seed -> result."""
    groups: dict[str, dict[int, EvaluationResult]] = {}
    for r in results:
        match = SEED_SUFFIX.search(r.name)
        base, seed = (r.name[:match.start()], int(match.group(1))) if match else (r.name, 0)
        groups.setdefault(base, {})[seed] = r
    return groups


def seeds_table(results: list[EvaluationResult], metrics: tuple[str, ...] = ("EPE3D", "ROE", "RLE")) -> str:
    """Every run trained with more than one seed: each seed's value, the mean and the spread (max - min)."""
    groups = {name: runs for name, runs in seed_groups(results).items() if len(runs) > 1}
    if not groups:
        return ""
    lines = ["| run | metric | per seed | mean | spread |", "|---|---|---|---|---|"]
    for name, runs in groups.items():
        for metric in metrics:
            values = [runs[s].means[metric] for s in sorted(runs) if metric in runs[s].means]
            if values:
                per_seed = " / ".join(f"{v:.4f}" for v in values)
                lines.append(f"| {name} | {metric} | {per_seed} (seeds {', '.join(map(str, sorted(runs)))}) | "
                             f"{np.mean(values):.4f} | {max(values) - min(values):.4f} |")
    return "\n".join(lines) + "\n"


def table4_grid(results: list[EvaluationResult], metric: str = "EPE3D") -> str:
    """Table 4's layout: supervision mode x (total, K=1, K=5, K=5 converging), the mean of ``metric`` over
    the seeds that ran (their count in brackets when more than one); "not run" where none did, "–" where the
    runs have no such metric (ROE and RLE of total flow)."""
    cells: dict[tuple[str, str], list[float]] = {}
    for r in results:
        match = ROW_NAME.match(r.name)
        if match:  # a run without the metric (ROE / RLE of total flow) is a cell with no value: "–"
            values = cells.setdefault((match["mode"], match["column"]), [])
            if metric in r.means:
                values.append(r.means[metric])
    if not cells:
        return ""
    # Table 4's nine cells always; the converging setting's column where it ran
    columns = [c for c in TABLE4_COLUMNS if c != "k5-conv" or any(col == c for _, col in cells)]
    lines = [f"| {metric} | " + " | ".join(TABLE4_COLUMNS[c] for c in columns) + " |",
             "|---" * (len(columns) + 1) + "|"]
    for mode in TABLE4_MODES:
        row = []
        for c in columns:
            values = cells.get((mode, c))
            row.append("not run" if values is None else "–" if not values else
                       f"{np.mean(values):.3f}" + (f" ({len(values)} seeds)" if len(values) > 1 else ""))
        lines.append(f"| {mode} | " + " | ".join(row) + " |")
    baselines = {r.name: r.means[metric] for r in results if r.name in ("icp", "zero", "nsfp", "nsfp-fast")
                 and metric in r.means}
    for name, value in baselines.items():
        lines.append(f"| {name} (baseline) | {value:.3f} |" + " |" * (len(columns) - 1))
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


def running_mean(points: list[tuple[int, float]], window: int) -> list[tuple[int, float]]:
    """(step, value) pairs averaged over ``window`` consecutive logged values, at the window's last step."""
    if window <= 1 or len(points) < window:
        return points
    values = np.convolve([v for _, v in points], np.ones(window) / window, mode="valid")
    return list(zip([s for s, _ in points][window - 1:], values.tolist()))


def plot_loss_curves(root: Path, path: Path, term: str = "train/loss_total", window: int = 5) -> None:
    """``term`` against the step for every run of ``root`` with a ``logs/metrics.csv``: one panel per
    supervision mode (the losses of different modes are not comparable), second seeds dashed, each curve
    the running mean of ``window`` logged values (a logged value is one batch's loss: mostly noise)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves: dict[str, list[tuple[str, list[tuple[int, float]]]]] = {}
    for log in sorted(root.glob("*/logs/metrics.csv")):
        points = read_curve(log, term)
        if points:
            name = log.parents[1].name
            mode = next((m for m in TABLE4_MODES if f"{m}-" in name), "other")
            curves.setdefault(mode, []).append((name, points))
    panels = [m for m in (*TABLE4_MODES, "other") if m in curves] or ["other"]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.5), squeeze=False)
    for ax, mode in zip(axes[0], panels):
        for name, points in curves.get(mode, []):
            ax.plot(*zip(*running_mean(points, window)), linewidth=1.1, label=name, linestyle="--" if SEED_SUFFIX.search(name) else "-")
        ax.set_title(mode)
        ax.set_xlabel("optimiser step")
        ax.set_ylabel(f"{term}, running mean of {window} logs (log)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        if curves.get(mode):
            ax.legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def read_curve(log: Path, term: str) -> list[tuple[int, float]]:
    """(step, value) of ``term`` in a Lightning CSV log, the rows that logged it."""
    with open(log) as f:
        return [(int(r["step"]), float(r[term])) for r in csv.DictReader(f) if r.get(term)]


def plot_variant_curves(root: Path, path: Path, variants: tuple[str, ...],
                        terms: tuple[str, ...] = ("train/loss_total", "train/grad_norm_pose"), window: int = 5,
                        per_row: int = 5) -> None:
    """Runs named ``<setting>-<variant>`` side by side: one column per setting (``per_row`` settings to a
    row of panels), one row per logged ``term``, one curve per variant (running mean of ``window`` logged
    values, log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings: dict[str, dict[str, Path]] = {}
    for log in sorted(root.glob("*/logs/metrics.csv")):
        name = log.parents[1].name
        variant = next((v for v in variants if name.endswith(f"-{v}")), None)
        if variant is not None:
            settings.setdefault(name[:-len(variant) - 1], {})[variant] = log
    if not settings:
        raise ValueError(f"{root}: no run named <setting>-{'|'.join(variants)} with logs/metrics.csv")
    columns = min(per_row, len(settings))
    blocks = -(-len(settings) // columns)
    fig, axes = plt.subplots(len(terms) * blocks, columns, figsize=(3.6 * columns, 3.0 * len(terms) * blocks),
                             squeeze=False)
    for index in range(len(settings), blocks * columns):  # the empty places of the last row of panels
        for term_row in range(len(terms)):
            axes[(blocks - 1) * len(terms) + term_row][index % columns].set_visible(False)
    for index, (setting, logs) in enumerate(settings.items()):
        block, column = divmod(index, columns)
        for term_row, term in enumerate(terms):
            row = block * len(terms) + term_row
            ax = axes[row][column]
            for variant in variants:
                points = read_curve(logs[variant], term) if variant in logs else []
                if points:
                    ax.plot(*zip(*running_mean(points, window)), linewidth=1.1, label=variant)
            ax.set_yscale("log")
            ax.grid(alpha=0.3)
            ax.set_title(setting if term_row == 0 else "", fontsize=9)
            ax.set_xlabel("optimiser step" if term_row == len(terms) - 1 else "")
            ax.set_ylabel(term.split("/")[-1] if column == 0 else "")
            if index == 0 and term_row == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_run_curves(runs: dict[str, Path], path: Path, terms: tuple[str, ...] = (
        "train/loss_total", "train/loss_rigid", "val/EPE3D", "val/ROE", "val/RLE"),
        baselines: dict[str, dict[str, float]] | None = None, window: int = 10) -> None:
    """Whole runs side by side: one panel per logged ``term`` (training terms as running means of
    ``window`` logs, validation terms as logged), one curve per run (label -> run folder), and each
    baseline's value of a validation metric as a horizontal line (label -> metrics, e.g. ICP's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    logs = {label: Path(folder) / "logs" / "metrics.csv" for label, folder in runs.items()}
    missing = [str(log) for log in logs.values() if not log.is_file()]
    if missing:
        raise ValueError(f"no training log: {', '.join(missing)}")
    fig, axes = plt.subplots(1, len(terms), figsize=(3.6 * len(terms), 3.4), squeeze=False)
    for ax, term in zip(axes[0], terms):
        for label, log in logs.items():
            points = read_curve(log, term)
            if points and term.startswith("train/"):
                points = running_mean(points, window)
            if points:
                ax.plot(*zip(*points), linewidth=1.1, label=label, marker="o" if term.startswith("val/") else None,
                        markersize=3)
        metric = term.split("/")[-1]
        for (label, metrics), style in zip((baselines or {}).items(), (":", "-.", "--")):
            if term.startswith("val/") and metric in metrics:
                ax.axhline(metrics[metric], color="grey", linestyle=style, linewidth=1, label=label)
        ax.set_title(metric, fontsize=9)
        ax.set_xlabel("optimiser step")
        ax.grid(alpha=0.3)
        if term.startswith("train/"):
            ax.set_yscale("log")
    axes[0][0].legend(fontsize=7)
    handles, labels = axes[0][-1].get_legend_handles_labels()
    if labels:
        axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def by_motion_size(evaluation: Path, zero: Path, metric: str = "RLE", groups: int = 4) -> str:
    """A model's per-pair ``metric`` in groups of pairs by the size of their true motion, beside zero motion's.

    ``evaluation`` and ``zero``: ``egoflow test`` folders of the model and of ``--baseline zero`` on the same
    pairs; zero motion's RLE (ROE) of a pair is the length of its true translation (angle of its rotation), so
    the pairs are sorted by it and split into ``groups`` of equal count. Shows whether an error is a floor
    that small motions fall under or a share of the motion."""
    def per_pair(folder: Path) -> dict[str, float]:
        with open(folder / "per_pair.csv", newline="") as file:
            return {row["pair_id"]: float(row[metric]) for row in csv.DictReader(file)}

    model, baseline = per_pair(evaluation), per_pair(zero)
    if model.keys() != baseline.keys():
        raise ValueError(f"{evaluation} and {zero} scored different pairs")
    ids = sorted(baseline, key=lambda i: (baseline[i], i))
    lines = [f"| true motion ({metric} of zero motion) | pairs | {metric}: model | zero motion | model / zero |",
             "|---|---|---|---|---|"]
    for part in np.array_split(np.array(ids), groups):
        ours, theirs = (float(np.mean([table[i] for i in part])) for table in (model, baseline))
        lines.append(f"| {baseline[part[0]]:.3f}–{baseline[part[-1]]:.3f} | {len(part)} | {ours:.3f} | {theirs:.3f} "
                     f"| {ours / theirs:.2f} |")
    return "\n".join(lines) + "\n"


def main(root: Path, evaluation: str = "test") -> None:
    """The tables and figures of a study folder; ``evaluation``: which of each run's evaluation folders the
    tables read (``test-8192``: tables named ``table_test-8192.md`` etc., beside those of ``test``)."""
    from egoflow.evaluation.step_diagnostics import plot_residual_vs_step

    results = collect(root, evaluation)
    if not results:
        raise SystemExit(f"{root}: no metrics.json found in RUN/{evaluation}")
    tag = "" if evaluation == "test" else f"_{evaluation}"
    table = markdown_table(results)
    write_atomic(root / f"table{tag}.md", table.encode())
    plot_error_histogram(results, root / f"epe3d_histograms{tag}.png")
    plot_loss_curves(root, root / "loss_curves.png")
    print(table)
    for name, text in ((f"table4{tag}.md", table4_grid(results)), (f"seeds{tag}.md", seeds_table(results))):
        if text:
            write_atomic(root / name, text.encode())
            print(text)
    sweeps = iteration_sweeps(root)
    if sweeps:
        text = "".join(f"\n{sweep_table(sweeps, m)}" for m in ("EPE3D", "RLE", "ROE"))
        write_atomic(root / "iters_table.md", text.encode())
        print(text)
        longest = {name: runs[max(runs)]["refinement_steps"] for name, runs in sweeps.items()
                   if "refinement_steps" in runs[max(runs)]}
        if longest:
            plot_residual_vs_step(longest, root / "residual_vs_step.png")
    checks = refinement_checks(root)
    if checks:
        write_atomic(root / "refinement_check.md", checks.encode())
        print(checks)


if __name__ == "__main__":
    if len(sys.argv) in (4, 5) and sys.argv[1] == "--by-motion":
        print(by_motion_size(Path(sys.argv[2]), Path(sys.argv[3]), *sys.argv[4:]), end="")
    elif len(sys.argv) in (2, 3) and not sys.argv[1].startswith("--"):
        main(Path(sys.argv[1]), *sys.argv[2:])
    else:
        raise SystemExit("usage: python -m egoflow.evaluation.study_report STUDY_FOLDER [EVALUATION_FOLDER=test]\n"
                         "       python -m egoflow.evaluation.study_report --by-motion EVALUATION ZERO_EVALUATION [METRIC=RLE]")
