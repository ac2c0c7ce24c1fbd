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

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.files import save_figure, write_atomic
from egoflow import metrics
from egoflow.metric_labels import EVALUATION_LABELS
from egoflow.data.dataset import PairDataset, UnlabelledDataError
from egoflow.evaluation.step_diagnostics import StepTable, step_rows

Predictor = Callable[[Tensor, Tensor], tuple[Tensor, Optional[Tensor]]]
METRIC_ORDER = tuple(EVALUATION_LABELS)


@dataclass
class Prediction:
    """One evaluated pair as the predictor saw it (numpy, HPL frame)."""

    pc1: np.ndarray
    flow: np.ndarray
    flow_gt: np.ndarray
    pose: Optional[np.ndarray]
    pc2: Optional[np.ndarray] = None        # the second cloud as evaluated (`egoflow view` draws it)
    pose_gt: Optional[np.ndarray] = None    # the pair's true relative pose, where it has one


@dataclass
class EvaluationResult:
    name: str
    means: dict[str, float]
    per_pair: list[dict]                      # pair_id, every metric, seconds
    point_errors: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # all EPE3D values
    seconds_per_pair: float = 0.0
    predictions: dict = field(repr=False, default_factory=dict)  # pair_id -> Prediction, for the kept pairs
    steps: list = field(default_factory=list)  # per-step refinement table (step_diagnostics.StepTable rows), if any
    # over several draws of the points (egoflow.evaluation.suite.over_seeds): per metric its std, min and
    # max over the draws, and each draw's seed and figures; per_pair then holds every draw's rows
    spread: dict = field(default_factory=dict)
    seeds: list = field(default_factory=list)

    @property
    def pairs(self) -> int:
        """Pairs evaluated (in each draw)."""
        return len(self.per_pair) // max(1, len(self.seeds))


def evaluate(name: str, predictor: Predictor, samples: Iterable[dict], device: str | torch.device = "cpu",
             total: Optional[int] = None, progress: bool = True, keep: Optional[int] = 0) -> EvaluationResult:
    """Run ``predictor`` over ``samples`` (dicts as :class:`egoflow.data.dataset.PairDataset` yields, unbatched).

    ``keep``: how many of the first pairs' predictions to keep in ``result.predictions`` (None = all)."""
    acc, step_table = metrics.MetricAccumulator(), StepTable()
    rows, errors, seconds, kept = [], [], 0.0, {}
    columns = (TextColumn(f"[bold]{name}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, disable=not progress, transient=True) as bar:
        task = bar.add_task(name, total=total)
        for index, sample in enumerate(samples):
            # FILE: pair ID where the samples come from files, for an error about this pair
            pair = samples.pair_name(index) if isinstance(samples, PairDataset) else f"{name}: pair {sample['pair_id']}"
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
            if bool(sample["has_pose"]):  # static and dynamic points need the true pose, not a predicted one
                row |= metrics.motion_class_metrics(pc1[0], flow[0], flow_gt, sample["pose"].to(device))
            acc.add(row, pair)
            if steps and has_pose:
                step_table.add(step_rows([s[0] for s in steps[0]], sample["pose"].to(device)))
            errors.append(torch.linalg.vector_norm(flow[0] - flow_gt, dim=-1).cpu().numpy())
            rows.append({"pair_id": sample["pair_id"], **row, "seconds": elapsed})
            if keep is None or len(kept) < keep:
                kept[sample["pair_id"]] = Prediction(
                    pc1[0].cpu().numpy(), flow[0].cpu().numpy(), flow_gt.cpu().numpy(),
                    None if pose is None else pose[0].cpu().double().numpy(), pc2[0].cpu().numpy(),
                    sample["pose"].double().numpy() if bool(sample["has_pose"]) else None)
            bar.advance(task)
    if not rows:
        raise DataFormatError(None, f"{name}: nothing to evaluate (no pairs)")
    return EvaluationResult(name, metrics.with_class_means(acc.means()), rows, np.concatenate(errors),
                            seconds / len(rows), kept,
                            step_table.rows() if step_table.pairs else [])


def write_result(result: EvaluationResult, out_dir: Path, extra: Optional[dict] = None) -> None:
    """``metrics.json`` (means, timing, provenance) and ``per_pair.csv`` in ``out_dir``, each written
    atomically: a failed or interrupted write leaves the earlier file, never half of one."""
    import io


    out_dir.mkdir(parents=True, exist_ok=True)
    payload = {"name": result.name, "pairs": result.pairs, "metrics": result.means,
               "seconds_per_pair": result.seconds_per_pair, **(extra or {})}
    if result.spread:
        payload |= {"spread": result.spread, "seeds": result.seeds}
    if result.steps:
        payload["refinement_steps"] = result.steps
    write_atomic(out_dir / "metrics.json", json.dumps(payload, indent=2).encode())
    errors = io.BytesIO()
    np.save(errors, result.point_errors.astype(np.float32))  # for later histograms
    write_atomic(out_dir / "point_errors.npy", errors.getvalue())
    keys = (["pair_id"] + ["seed"] * bool(result.seeds)
            + [k for k in METRIC_ORDER if any(k in row for row in result.per_pair)] + ["seconds"])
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


def robust_limits(values: np.ndarray, share: float = 0.9, margin: float = 0.15, least: float = 0.5) -> np.ndarray:
    """(k, 2) plot limits of (N, k) ``values``: per column, the shortest interval that holds ``share`` of
    the values (the bulk, wherever it lies), widened by ``margin`` of its span on each side and to at
    least ``least`` in all. A few far points (a wall 25 m behind a scene that lies within 3 m) then fall
    outside the frame instead of shrinking the scene to a dot; where the wall is most of the cloud, it
    is the bulk. Non-finite rows are ignored."""
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values).all(axis=1)]
    if len(values) == 0:
        return np.tile([-least / 2, least / 2], (values.shape[1], 1))
    ordered = np.sort(values, axis=0)
    count = max(1, int(np.ceil(share * len(ordered))))
    spans = ordered[count - 1:] - ordered[:len(ordered) - count + 1]  # every window of `count` sorted values
    first = spans.argmin(axis=0)
    columns = np.arange(values.shape[1])
    lo, hi = ordered[first, columns], ordered[first + count - 1, columns]
    pad = np.maximum((hi - lo) * margin, (least - (hi - lo)) / 2)
    return np.stack([lo - pad, hi + pad], axis=1)


def _camera_view(points: np.ndarray) -> np.ndarray:
    """(N, 2) image-plane coordinates seen from the first camera (right, up: -x/z, y/z; HPL frame);
    points behind or at the camera are NaN."""
    z = points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        view = np.stack([-points[:, 0] / z, points[:, 1] / z], axis=1)
    view[~(z > 0.1)] = np.nan
    return view


def plot_qualitative(pc1: Tensor, flow_pred: Tensor, flow_gt: Tensor, path: Path, title: str = "") -> None:
    """The paper's qualitative render: pc1 blue; pc1 + predicted flow green where Acc3D relax holds;
    pc1 + true flow red where it fails. Two panels, each framed by the bulk of the points
    (:func:`robust_limits`): the first camera's view, and a top view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    good = metrics.accurate_relax(flow_pred, flow_gt).cpu().numpy()
    pc1, flow_pred, flow_gt = (t.detach().cpu().numpy() for t in (pc1, flow_pred, flow_gt))
    layers = ((pc1, "tab:blue", "pc1"), ((pc1 + flow_pred)[good], "tab:green", "pc1 + predicted (accurate)"),
              ((pc1 + flow_gt)[~good], "tab:red", "pc1 + true (missed)"))
    size = float(np.clip(4000 / max(len(pc1), 1), 0.3, 6.0))  # 512 points stay visible, 8192 do not blot
    # The camera's view is bounded by its field of view: most of it is kept; a top view reaches as far as
    # the farthest wall, so it is cropped to the bulk.
    panels = (("first camera's view", _camera_view, "right (x / z)", "up (y / z)", 0.98),
              ("top view", lambda p: np.stack([-p[:, 0], p[:, 2]], axis=1), "x right [m]", "z forward [m]", 0.9))
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2))
    for ax, (name, project, xlabel, ylabel, share) in zip(axes, panels):
        everything = project(np.concatenate([pc1, pc1 + flow_pred, pc1 + flow_gt]))
        (x0, x1), (y0, y1) = robust_limits(everything, share=share, least=0.05 if share > 0.95 else 0.5)
        for points, colour, label in layers:
            xy = project(points)
            ax.scatter(xy[:, 0], xy[:, 1], s=size, c=colour, label=label, linewidths=0)
        inside = ((everything[:, 0] >= x0) & (everything[:, 0] <= x1) & (everything[:, 1] >= y0)
                  & (everything[:, 1] <= y1)).mean()
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(f"{name} ({inside:.0%} of the points in frame)", fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, markerscale=max(1.0, 12 / size ** 0.5), fontsize=9,
               frameon=False)
    fig.suptitle(f"{title + ': ' if title else ''}Acc3D relax {good.mean():.1%}")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
