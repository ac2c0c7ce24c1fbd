"""Diagnostics of the K-step pose refinement: what each step does, and whether it converges.

*Per-step table* (``egoflow test --iters``): for every refinement step i of a K_i row, the size of
ΔT_i (rotation angle, translation length) and the residual pose error (ROE / RLE) of the partial
product ΔT_i⋯ΔT_1 against the ground truth, averaged over pairs; step 0 is the identity (no
refinement), so a converging model shows residuals falling and steps shrinking.

*Inference check*: one refinement step on an already aligned pair (T_gt·pc1, pc2) should move it
little, and one on a pair offset by ±0.3 m along x and z should move it back. Reported as the mean
step size on aligned pairs and the fraction of each offset undone by the step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import torch
from torch import Tensor

from egoflow.data_prep.io.files import save_figure
from egoflow import geometry, metrics
from egoflow.losses import partial_products

STEP_COLUMNS = ("step_rotation_deg", "step_translation_m", "residual_ROE", "residual_RLE")


def step_rows(steps: Sequence[Tensor], pose_gt: Tensor) -> list[dict[str, float]]:
    """One pair: rows for steps 0..K (``steps``: ΔT_i as (4, 4); ``pose_gt`` (4, 4))."""
    eye = torch.eye(4, dtype=torch.float64, device=pose_gt.device)
    gt = pose_gt.double()
    rows = [_row(0, eye, eye, gt)]
    for i, (step, partial) in enumerate(zip(steps, partial_products([s.double() for s in steps])), start=1):
        rows.append(_row(i, step.double(), partial, gt))
    return rows


def _row(i: int, step: Tensor, partial: Tensor, gt: Tensor) -> dict[str, float]:
    eye = torch.eye(3, dtype=torch.float64, device=gt.device)
    return {"step": i,
            "step_rotation_deg": float(metrics.rotation_error_deg(step[:3, :3], eye)),
            "step_translation_m": float(torch.linalg.vector_norm(step[:3, 3])),
            "residual_ROE": float(metrics.rotation_error_deg(partial[:3, :3], gt[:3, :3])),
            "residual_RLE": float(metrics.translation_error(partial[:3, 3], gt[:3, 3]))}


@dataclass
class StepTable:
    """Means over pairs of :func:`step_rows`, per step."""

    sums: dict[int, dict[str, float]] = field(default_factory=dict)
    pairs: int = 0

    def add(self, rows: list[dict[str, float]]) -> None:
        self.pairs += 1
        for row in rows:
            acc = self.sums.setdefault(int(row["step"]), dict.fromkeys(STEP_COLUMNS, 0.0))
            for key in STEP_COLUMNS:
                acc[key] += row[key]

    def rows(self) -> list[dict[str, float]]:
        return [{"step": i, **{k: v / self.pairs for k, v in acc.items()}} for i, acc in sorted(self.sums.items())]


def plot_residual_vs_step(tables: dict[str, list[dict]], path: Path) -> None:
    """Residual translation (RLE) and rotation (ROE) error after each step, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for label, rows in tables.items():
        steps = [r["step"] for r in rows]
        axes[0].plot(steps, [r["residual_RLE"] for r in rows], marker="o", markersize=3, label=label)
        axes[1].plot(steps, [r["residual_ROE"] for r in rows], marker="o", markersize=3, label=label)
    for ax, name in zip(axes, ("residual RLE [m]", "residual ROE [deg]")):
        ax.set_xlabel("refinement step (0 = identity)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].set_title("residual vs step")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=120)
    plt.close(fig)


OFFSETS = ((0.3, 0.0, 0.0), (-0.3, 0.0, 0.0), (0.0, 0.0, 0.3), (0.0, 0.0, -0.3))


def refinement_check(step_pose, samples: Iterable[dict], offsets: Sequence[Sequence[float]] = OFFSETS,
                     device: str | torch.device = "cpu") -> dict[str, float]:
    """One step on aligned and on offset pairs. ``step_pose(pc1 (1, N, 3), pc2 (1, M, 3)) -> ΔT (1, 4, 4)``.

    Returns the mean step on aligned pairs (``aligned_step_translation_m``, ``aligned_step_rotation_deg``)
    and, over the offsets, the mean fraction of the offset the step undid (1 = moved exactly back, 0 = did
    not move, < 0 = moved further away) and the mean residual offset after the step."""
    aligned_t, aligned_r, undone, residual, pairs = [], [], [], [], 0
    for sample in samples:
        if not bool(sample["has_pose"]):
            continue
        pairs += 1
        pc2 = sample["pc2"].to(device)[None]
        aligned = geometry.apply_pose(sample["pose"].to(device)[None], sample["pc1"].to(device)[None])
        with torch.no_grad():
            step = step_pose(aligned, pc2)[0].double()
            aligned_t.append(float(torch.linalg.vector_norm(step[:3, 3])))
            aligned_r.append(float(metrics.rotation_error_deg(step[:3, :3], torch.eye(3, dtype=torch.float64,
                                                                                        device=step.device))))
            for offset in offsets:
                o = torch.tensor(offset, dtype=aligned.dtype, device=device)
                moved = geometry.apply_pose(step_pose(aligned + o, pc2), aligned + o)
                # residual offset: where the (offset) cloud's centroid ended up relative to the aligned one
                left = (moved[0] - aligned[0]).mean(dim=0).double()
                residual.append(float(torch.linalg.vector_norm(left)))
                o64 = o.double()
                undone.append(float(1.0 - torch.dot(left, o64) / torch.dot(o64, o64)))
    if not pairs:
        raise ValueError("refinement check: no pair with a ground-truth pose")
    mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
    return {"pairs": pairs, "aligned_step_translation_m": mean(aligned_t),
            "aligned_step_rotation_deg": mean(aligned_r), "offset_m": max(abs(v) for o in offsets for v in o),
            "offset_fraction_undone": mean(undone), "offset_residual_m": mean(residual)}
