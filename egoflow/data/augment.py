"""HPLFlowNet's augmentation with the ground-truth pose kept consistent.

Both clouds get one random rotation about the vertical axis, a random shift and (only for
total-flow models: the paper omits every non-rigid transformation, so a decomposed model's
ego-motion stays rigid in every mode) a per-axis scaling; pc2 gets an extra shift; both get
jitter ``clip(sigma * randn, -clip, clip)`` as the reference computes it, so the published
``jitter_clip: 0`` adds no jitter at all. A static point with p2 = R p1 + t before stays static after: with p' = A p + a
for both clouds and p2'' = p2' + b, R' = A R Aᵀ and t' = A t + a + b − R' a.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from egoflow.data.config import AugmentSchema  # the run schema's section: its defaults are the only ones



def _yaw(angle: Tensor) -> Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    zero, one = torch.zeros_like(angle), torch.ones_like(angle)
    return torch.stack([c, zero, s, zero, one, zero, -s, zero, c]).reshape(3, 3)


def _jitter(n: int, cfg: AugmentSchema, generator: torch.Generator | None) -> Tensor:
    if cfg.jitter_clip <= 0 or cfg.jitter_sigma <= 0:  # clip(·, -0, 0) is exactly zero: skip the draw
        return torch.zeros(n, 3)
    return (torch.randn(n, 3, generator=generator) * cfg.jitter_sigma).clamp(-cfg.jitter_clip, cfg.jitter_clip)


def augment(sample: dict, cfg: AugmentSchema, generator: torch.Generator | None, keep_rigid: bool) -> dict:
    """Augment a sample in place of a copy: ``pc1``, ``pc2``, ``flow`` (N, 3) and optional ``pose`` (4, 4)."""
    pc1, pc2, flow = sample["pc1"], sample["pc2"], sample["flow"]
    uniform = lambda *shape: torch.rand(*shape, generator=generator, dtype=torch.float64)  # noqa: E731
    A = _yaw((uniform(()) * 2 - 1) * math.radians(cfg.rotation_deg))
    if not keep_rigid:
        A = A @ torch.diag(cfg.scale_low + uniform(3) * (cfg.scale_high - cfg.scale_low))
    a = (uniform(3) * 2 - 1) * cfg.shift
    b = (uniform(3) * 2 - 1) * cfg.pc2_shift
    A32, a32, b32 = A.float(), a.float(), b.float()

    target = (pc1 + flow) @ A32.T + a32 + b32          # where pc1's points go, after augmentation
    out = dict(sample)
    out["pc1"] = pc1 @ A32.T + a32 + _jitter(len(pc1), cfg, generator)
    out["flow"] = target - out["pc1"]
    out["pc2"] = pc2 @ A32.T + a32 + b32 + _jitter(len(pc2), cfg, generator)
    if sample.get("pose") is not None:
        pose = sample["pose"].double()
        R = A @ pose[:3, :3] @ torch.linalg.inv(A)        # A is a rotation here whenever the pose is used
        t = A @ pose[:3, 3] + a + b - R @ a
        new = torch.eye(4, dtype=torch.float64)
        new[:3, :3], new[:3, 3] = R, t
        out["pose"] = new.to(sample["pose"].dtype)
    return out
