"""Samples whose labels are garbage: an inference option that never reads the ground truth predicts the same
on them as on the true samples."""

from __future__ import annotations

import math

import numpy as np
import torch


def poisoned(samples: list[dict], seed: int = 3) -> list[dict]:
    """``samples`` (as PairDataset yields them) with flow ~ N(0, 50 m), NaN non-rigid flow and a mirrored pose."""
    rng = np.random.default_rng(seed)
    return [{**s, "flow": torch.from_numpy(rng.normal(0, 50, tuple(s["flow"].shape)).astype(np.float32)),
             "flow_nonrigid": torch.full_like(s["flow_nonrigid"], math.nan),
             "pose": torch.diag(torch.tensor([-1.0, -1.0, 1.0, 1.0], dtype=s["pose"].dtype))} for s in samples]
