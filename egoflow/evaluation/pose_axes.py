"""Per-axis ego-motion errors on held-out pairs: which components of the relative pose a model learned.

RLE and ROE are norms over the three axes; this splits them. For each axis of the translation (m) and of the
Euler angles (sxyz, degrees) it reports the model's mean absolute error, zero motion's (the ground truth's
mean absolute value), their ratio, and the correlation of prediction and ground truth over the pairs.
``python -m egoflow.evaluation.pose_axes CHECKPOINT DATA.h5 [--points 512] [--pairs 100]`` prints the table.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np
import torch

from egoflow import geometry

PosePredictor = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (pc1, pc2) -> (4, 4) pose


@dataclass(frozen=True)
class AxisError:
    component: str       # "t x", ..., "euler z"
    unit: str
    error: float         # mean |predicted - true|
    zero_motion: float   # mean |true|
    correlation: float   # over the pairs; nan when either side is constant

    @property
    def ratio(self) -> float:
        return self.error / self.zero_motion if self.zero_motion > 0 else math.nan


def euler_degrees(rotation: np.ndarray) -> np.ndarray:
    matrix = torch.from_numpy(np.asarray(rotation, dtype=np.float64))[None]
    return np.degrees(geometry.matrix_to_euler(matrix)[0].numpy())


def axis_errors(predict: PosePredictor, samples: Iterable[dict]) -> list[AxisError]:
    """Errors per axis of ``predict`` over the samples with a ground-truth pose (``PairDataset`` items)."""
    predicted, truth = [], []
    for sample in samples:
        if not bool(sample["has_pose"]):
            continue
        pose = np.asarray(predict(sample["pc1"].numpy(), sample["pc2"].numpy()), dtype=np.float64)
        gt = sample["pose"].numpy().astype(np.float64)
        predicted.append(np.concatenate([pose[:3, 3], euler_degrees(pose[:3, :3])]))
        truth.append(np.concatenate([gt[:3, 3], euler_degrees(gt[:3, :3])]))
    if not predicted:
        raise ValueError("no pair with a ground-truth pose")
    predicted, truth = np.stack(predicted), np.stack(truth)
    rows = []
    for column in range(6):
        p, g = predicted[:, column], truth[:, column]
        constant = p.std() == 0 or g.std() == 0
        rows.append(AxisError(f"{'t' if column < 3 else 'euler'} {'xyz'[column % 3]}", "m" if column < 3 else "°",
                              float(np.abs(p - g).mean()), float(np.abs(g).mean()),
                              math.nan if constant else float(np.corrcoef(p, g)[0, 1])))
    return rows


def markdown(rows: list[AxisError]) -> str:
    lines = ["| component | model mean abs err | zero motion | ratio | correlation |", "|---|---|---|---|---|"]
    lines += [f"| {r.component} [{r.unit}] | {r.error:.3f} | {r.zero_motion:.3f} | {r.ratio:.2f} "
              f"| {r.correlation:.2f} |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    from egoflow.data.dataset import PairDataset, evaluation_sampling
    from egoflow.evaluation.loading import load_network
    from egoflow.data.config import DataConfig, evaluation_max_depth

    parser = argparse.ArgumentParser(prog="python -m egoflow.evaluation.pose_axes", description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="a checkpoint path or pretrained:NAME")
    parser.add_argument("data", help="a schema-v1 pair file with poses")
    parser.add_argument("--points", type=int, default=512, help="points per cloud, drawn as `egoflow test` draws them")
    parser.add_argument("--pairs", type=int, default=100, help="the first N pairs of DATA")
    args = parser.parse_args(argv)

    loaded = load_network(args.checkpoint)
    network = loaded.network
    # `egoflow test`'s depth cut (the checkpoint's) and the schema's evaluation seed
    sampling = evaluation_sampling(args.points, evaluation_max_depth(loaded.stored), DataConfig().eval_seed)
    pairs = PairDataset([args.data], sampling, train=False)
    count = min(args.pairs, len(pairs))

    def predict(pc1: np.ndarray, pc2: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return network(torch.from_numpy(pc1)[None], torch.from_numpy(pc2)[None]).pose[0].double().numpy()
    try:
        rows = axis_errors(predict, (pairs[i] for i in range(count)))
    except ValueError as error:
        raise SystemExit(f"{args.data}: {error}") from None
    print(f"{args.checkpoint} on {count} pairs of {args.data}, {args.points} points")
    print(markdown(rows), end="")


if __name__ == "__main__":
    main()
