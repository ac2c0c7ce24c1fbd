"""Per-axis ego-motion errors of a model on held-out pairs: which components of the relative pose it learned.

RLE and ROE are norms over the three axes; this splits them. For each axis of the translation (m) and of the
Euler angles (sxyz, degrees) it prints the model's mean absolute error, zero motion's (the ground truth's mean
absolute value), the ratio, and the correlation of prediction and ground truth over the pairs. Used by
docs/evidence/cpu_recipe.md. Usage: python scripts/pose_axes.py CHECKPOINT DATA.h5 [--points 512] [--pairs 100]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import torch

import egoflow
from egoflow import geometry
from egoflow.data.dataset import PairDataset, SamplingConfig


def euler_deg(rotation: np.ndarray) -> np.ndarray:
    return geometry.matrix_to_euler(torch.from_numpy(rotation)[None].double())[0].numpy() * 180 / math.pi


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("data")
    parser.add_argument("--points", type=int, default=512, help="points per cloud, drawn as `egoflow test` draws them")
    parser.add_argument("--pairs", type=int, default=100, help="the first N pairs of DATA")
    args = parser.parse_args()

    model = egoflow.load_model(args.checkpoint)
    pairs = PairDataset([args.data], SamplingConfig(num_points=args.points), train=False)
    pred_t, gt_t, pred_r, gt_r = [], [], [], []
    for i in range(min(args.pairs, len(pairs))):
        sample = pairs[i]
        if sample.get("pose") is None:
            continue
        pose = model.predict(sample["pc1"].numpy(), sample["pc2"].numpy()).pose
        gt = sample["pose"].numpy()
        pred_t.append(pose[:3, 3]), gt_t.append(gt[:3, 3])
        pred_r.append(euler_deg(pose[:3, :3])), gt_r.append(euler_deg(gt[:3, :3]))
    if not pred_t:
        raise SystemExit(f"{args.data}: no pair with a ground-truth pose")
    print(f"{args.checkpoint} on {len(pred_t)} pairs of {args.data}, {args.points} points")
    print("| component | model mean abs err | zero motion | ratio | correlation |")
    print("|---|---|---|---|---|")
    for name, pred, gt, unit in (("t", pred_t, gt_t, "m"), ("euler", pred_r, gt_r, "°")):
        pred, gt = np.stack(pred), np.stack(gt)
        for axis in range(3):
            err, zero = np.abs(pred[:, axis] - gt[:, axis]).mean(), np.abs(gt[:, axis]).mean()
            corr = np.corrcoef(pred[:, axis], gt[:, axis])[0, 1] if pred[:, axis].std() > 0 else float("nan")
            print(f"| {name} {'xyz'[axis]} [{unit}] | {err:.3f} | {zero:.3f} | {err / zero:.2f} | {corr:.2f} |")


if __name__ == "__main__":
    main()
