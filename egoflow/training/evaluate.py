"""One evaluation harness for networks and baselines: per-pair metrics, means, files and pictures.

A *predictor* maps (pc1 (1, N, 3), pc2 (1, M, 3)) to (flow (1, N, 3), pose (1, 4, 4) or None), or to
(flow, pose, steps) where ``steps`` are the refinement steps ΔT_i (1, 4, 4) for the per-step table.
Evaluation follows the published protocol: batch size 1, all points of a pair (unless the
sampling config says otherwise), metrics averaged over points, then over pairs.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Optional

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from torch import Tensor

from data_prep.io._files import save_figure, write_atomic
from egoflow import metrics
from egoflow.metric_labels import METRIC_LABELS
from egoflow.data.dataset import UnlabelledDataError
from egoflow.training.refinement import StepTable, step_rows

Predictor = Callable[[Tensor, Tensor], tuple[Tensor, Optional[Tensor]]]
METRIC_ORDER = tuple(METRIC_LABELS)


@dataclass
class Prediction:
    """One evaluated pair as the predictor saw it (numpy, HPL frame)."""

    pc1: np.ndarray
    flow: np.ndarray
    flow_gt: np.ndarray
    pose: Optional[np.ndarray]


@dataclass
class EvaluationResult:
    name: str
    means: dict[str, float]
    per_pair: list[dict]                      # pair_id, every metric, seconds
    point_errors: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # all EPE3D values
    seconds_per_pair: float = 0.0
    predictions: dict = field(repr=False, default_factory=dict)  # pair_id -> Prediction, for the kept pairs
    steps: list = field(default_factory=list)  # per-step refinement table (refinement.StepTable rows), if any


def evaluate(name: str, predictor: Predictor, samples: Iterable[dict], device: str | torch.device = "cpu",
             total: Optional[int] = None, progress: bool = True, keep: Optional[int] = 0) -> EvaluationResult:
    """Run ``predictor`` over ``samples`` (dicts as :class:`egoflow.data.PairDataset` yields, unbatched).

    ``keep``: how many of the first pairs' predictions to keep in ``result.predictions`` (None = all)."""
    acc, step_table = metrics.MetricAccumulator(), StepTable()
    rows, errors, seconds, kept = [], [], 0.0, {}
    columns = (TextColumn(f"[bold]{name}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, disable=not progress, transient=True) as bar:
        task = bar.add_task(name, total=total)
        for sample in samples:
            if not bool(sample.get("has_flow", True)):
                raise UnlabelledDataError(f"{name}: pair {sample['pair_id']} has no ground-truth flow to evaluate "
                                          "against")
            pc1 = sample["pc1"].to(device)[None]
            pc2 = sample["pc2"].to(device)[None]
            start = time.perf_counter()
            with torch.no_grad():
                flow, pose, *steps = predictor(pc1, pc2)
            if torch.device(device).type == "cuda":
                torch.cuda.synchronize()
            elapsed = time.perf_counter() - start
            seconds += elapsed
            flow_gt = sample["flow"].to(device)
            has_pose = bool(sample["has_pose"]) and pose is not None
            row = metrics.pair_metrics(
                pc1[0], flow[0], flow_gt, proj=sample["proj"].to(device) if bool(sample["has_proj"]) else None,
                pose_pred=pose[0] if has_pose else None,
                pose_gt=sample["pose"].to(device) if has_pose else None)
            acc.add(row)
            if steps and has_pose:
                step_table.add(step_rows([s[0] for s in steps[0]], sample["pose"].to(device)))
            errors.append(torch.linalg.vector_norm(flow[0] - flow_gt, dim=-1).cpu().numpy())
            rows.append({"pair_id": sample["pair_id"], **row, "seconds": elapsed})
            if keep is None or len(kept) < keep:
                kept[sample["pair_id"]] = Prediction(pc1[0].cpu().numpy(), flow[0].cpu().numpy(),
                                                     flow_gt.cpu().numpy(),
                                                     None if pose is None else pose[0].cpu().double().numpy())
            bar.advance(task)
    if not rows:
        raise ValueError(f"{name}: nothing to evaluate (empty data set)")
    return EvaluationResult(name, acc.means(), rows, np.concatenate(errors), seconds / len(rows), kept,
                            step_table.rows() if step_table.pairs else [])


def write_result(result: EvaluationResult, out_dir: Path, extra: Optional[dict] = None) -> None:
    """``metrics.json`` (means, timing, provenance) and ``per_pair.csv`` in ``out_dir``, each written
    atomically: a failed or interrupted write leaves the earlier file, never half of one."""
    import io


    out_dir.mkdir(parents=True, exist_ok=True)
    payload = {"name": result.name, "pairs": len(result.per_pair), "metrics": result.means,
               "seconds_per_pair": result.seconds_per_pair, **(extra or {})}
    if result.steps:
        payload["refinement_steps"] = result.steps
    write_atomic(out_dir / "metrics.json", json.dumps(payload, indent=2).encode())
    errors = io.BytesIO()
    np.save(errors, result.point_errors.astype(np.float32))  # for later histograms
    write_atomic(out_dir / "point_errors.npy", errors.getvalue())
    keys = ["pair_id"] + [k for k in METRIC_ORDER if k in result.per_pair[0]] + ["seconds"]
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=keys, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(result.per_pair)
    write_atomic(out_dir / "per_pair.csv", table.getvalue().encode())


def plot_error_histogram(results: list[EvaluationResult], path: Path, bins: int = 50) -> None:
    """EPE3D histogram of one or several runs (50 bins, log frequency), as in the paper's Fig. 5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    top = max(float(np.percentile(r.point_errors, 99.5)) for r in results) or 1.0
    edges = np.linspace(0.0, top, bins + 1)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    colours = plt.get_cmap("tab10" if len(results) <= 10 else "tab20").colors  # one colour per run
    for r, colour in zip(results, colours):
        ax.hist(np.clip(r.point_errors, 0, top), bins=edges, histtype="step", log=True, linewidth=1.5,
                color=colour, label=f"{r.name} (EPE3D {r.means['EPE3D']:.3f} m)")
    ax.set_xlabel("EPE3D per point [m]")
    ax.set_ylabel("points (log)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_qualitative(pc1: Tensor, flow_pred: Tensor, flow_gt: Tensor, path: Path, title: str = "") -> None:
    """The paper's qualitative render, seen from above: pc1 blue; pc1 + predicted flow green where
    Acc3D relax holds; pc1 + true flow red where it fails."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    good = metrics.accurate_relax(flow_pred, flow_gt).cpu().numpy()
    pc1, flow_pred, flow_gt = (t.detach().cpu().numpy() for t in (pc1, flow_pred, flow_gt))
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.scatter(-pc1[:, 0], pc1[:, 2], s=0.3, c="tab:blue", label="pc1")
    warped = pc1 + flow_pred
    ax.scatter(-warped[good, 0], warped[good, 2], s=0.3, c="tab:green", label="pc1 + predicted (accurate)")
    target = pc1 + flow_gt
    ax.scatter(-target[~good, 0], target[~good, 2], s=0.3, c="tab:red", label="pc1 + true (missed)")
    ax.set_xlabel("x right [m]")
    ax.set_ylabel("z forward [m]")
    ax.set_aspect("equal")
    ax.set_title(title or f"Acc3D relax {good.mean():.2%}")
    ax.legend(markerscale=10, fontsize=8, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=120)
    plt.close(fig)
