"""The LightningModule: the paper's losses per training mode on top of an EgoFlow network."""

from __future__ import annotations

import functools
import math
import random
from typing import Any, Optional

import lightning as L
import torch
from torch import Tensor

from egoflow.base.errors import EgoflowError
from egoflow import geometry, losses, metrics
from egoflow.data.dataset import UnlabelledDataError
from egoflow.precision import float32_region
from egoflow.training.config import run_settings


class NonFiniteLossError(EgoflowError, RuntimeError):
    """Raised instead of silently skipping a batch whose loss is NaN or infinite."""


class DivergenceError(EgoflowError, RuntimeError):
    """The training loss has run away from its best level: stopped rather than trained on to metre-scale errors."""


class DivergenceGuard:
    """A running mean (EMA) of the total loss, compared with its lowest value once ``warmup`` steps are seen.

    A diverging run's loss grows by orders of magnitude within tens of steps (docs/evidence/gradient_path.md),
    while batch-to-batch noise moves the running mean by far less than ``factor``.
    """

    def __init__(self, factor: Optional[float], warmup: int = 20, smoothing: float = 0.1):
        self.factor, self.warmup, self.smoothing = factor, warmup, smoothing
        self.mean: Optional[float] = None
        self.lowest = math.inf
        self.lowest_step = -1
        self.seen = 0

    def update(self, loss: float, step: int) -> Optional[str]:
        """Feed one step's loss; returns why the run diverged, or None."""
        self.mean = loss if self.mean is None else (1 - self.smoothing) * self.mean + self.smoothing * loss
        self.seen += 1
        if self.seen < self.warmup:
            return None
        if self.mean < self.lowest:
            self.lowest, self.lowest_step = self.mean, step
        if self.factor is not None and self.mean > self.factor * self.lowest:
            return (f"the training loss diverged at step {step}: its running mean {self.mean:.4g} is over "
                    f"{self.factor:g}x its lowest, {self.lowest:.4g} at step {self.lowest_step} (lower --lr, "
                    f"set --gradient-clip, or raise train.divergence_factor)")
        return None


class EgoFlowModule(L.LightningModule):
    """Trains ``model`` (total-flow or decomposed) with the weights of ``mode`` (full, hybrid, self).

    ``config`` is the whole resolved run configuration; it is saved in every checkpoint
    (``hparams``) so a checkpoint rebuilds its model without the YAML it came from.
    """

    def __init__(self, config: dict[str, Any]):
        super().__init__()
        self.save_hyperparameters({"config": config})
        from egoflow.models.egoflow_net import build_model  # late import: the model registry pulls in the lattice code

        self.config = config
        self.model = build_model(config["model"])
        train = run_settings(config).train
        self.weights = losses.LossWeights(**{**vars(losses.MODE_WEIGHTS[train.mode]),
                                             **train.loss_weights.model_dump()})
        self.decomposed = config["model"]["variant"] != "total"
        self.refine = train.refine
        self.mode, self.seed = train.mode, train.seed
        self.divergence = DivergenceGuard(train.divergence_factor)
        if self.decomposed:
            init_pose_net(self.model.pose_net, train.pose_init)

    # --- forward -------------------------------------------------------------------------------
    def forward(self, pc1: Tensor, pc2: Tensor, iters: Optional[int] = None, **reuse):
        """``reuse``: ``keep_source`` / ``target`` of :meth:`EgoFlowNet.forward` (the cycle's two passes)."""
        detach = self.training and self.refine.detach_between_steps
        lattice_gradient = self.training and self.refine.lattice_gradient
        return self.model(pc1, pc2, iters=iters, detach_between_steps=detach, lattice_gradient=lattice_gradient,
                          **reuse)

    def training_iterations(self) -> Optional[int]:
        """K_t of this batch: the config's ``iters_train``, or a draw from ``refine.random_iters`` so the step
        map cannot count steps. Seeded by (seed, step), so every DDP rank draws the same K."""
        bounds = self.refine.random_iters
        if not bounds or not self.training:
            return None
        return draw_iterations(bounds, self.seed, self.global_step)

    # --- losses --------------------------------------------------------------------------------
    def loss_terms(self, batch: dict, w: Optional[losses.LossWeights] = None) -> dict[str, Tensor]:
        """The loss terms of one batch under weights ``w`` (the run's own by default) and their weighted sum
        as ``"total"``: what a training step minimises, for the benchmarks and tests that run a step."""
        w = w or self.weights
        if w.supervised and not bool(batch["has_flow"].all()):
            missing = [p for p, f in zip(batch["pair_id"], batch["has_flow"]) if not f]
            raise UnlabelledDataError(f"mode {self.mode!r} needs ground-truth flow, but pairs "
                                      f"{missing} have none: train unlabelled data with --mode self")
        iters = self.training_iterations()
        # The cycle's second pass targets pc1, unmoved: the first pass keeps its lattice and pose features.
        out = self(batch["pc1"], batch["pc2"], iters=iters, keep_source=w.self_supervised)
        terms: dict[str, Tensor] = {}
        has_pose = bool(batch["has_pose"].all())
        # The model runs under the trainer's autocast; the loss terms and their reductions stay float32.
        region = functools.partial(float32_region, batch["pc1"].device)
        with region():
            anchor = self._first_pass_terms(batch, out, w, has_pose, terms)
        if anchor is not None:
            backward = self(anchor, batch["pc1"], iters=iters, target=out.source).flow
            with region():
                terms["forward_backward"] = losses.cycle_loss(batch["pc1"], anchor, backward)
        weight_of = {"epe3d": w.epe3d, "nonrigid": w.nonrigid, "rigid": w.rigid,
                     "nearest_neighbour": w.nearest_neighbour, "forward_backward": w.forward_backward}
        with region():
            terms["total"] = sum(weight_of[k] * v for k, v in terms.items())
        return terms

    def _first_pass_terms(self, batch: dict, out, w: losses.LossWeights, has_pose: bool,
                          terms: dict[str, Tensor]) -> Optional[Tensor]:
        """The terms of the first pass into ``terms``; with self-supervision, the cycle's anchor (where
        the second pass starts), else None."""
        if w.epe3d > 0:
            terms["epe3d"] = losses.end_point_error(out.flow, batch["flow"])
        if self.decomposed and has_pose and w.nonrigid > 0:
            terms["nonrigid"] = losses.end_point_error(out.flow_nonrigid, batch["flow_nonrigid"])
        if self.decomposed and has_pose and w.rigid > 0:
            euler_gt = geometry.matrix_to_euler(batch["pose"][:, :3, :3])
            t_gt = batch["pose"][:, :3, 3]
            if self.refine.supervise == "every_step" and out.iteration_poses:
                weights = losses.refinement_step_weights(len(out.iteration_poses), self.refine.step_weights,
                                                         self.refine.gamma)
                terms["rigid"] = losses.every_step_rigid_loss(out.iteration_poses, euler_gt, t_gt, w.rotation,
                                                              weights)
            else:
                terms["rigid"] = losses.rigid_loss(out.euler, out.translation, euler_gt, t_gt, w.rotation)
        if not w.self_supervised:
            return None
        warped = batch["pc1"] + out.flow
        nearest = losses.nearest_neighbours(warped, batch["pc2"])
        terms["nearest_neighbour"] = losses.nearest_neighbour_loss(warped, nearest)
        return losses.anchor_points(warped, nearest)

    def training_step(self, batch: dict, batch_idx: int) -> Tensor:
        terms = self.loss_terms(batch)
        # Decided on the loss averaged over DDP ranks, so every rank stops at the same step.
        total = float(self.trainer.strategy.reduce(terms["total"].detach(), reduce_op="mean")) \
            if self._trainer is not None else float(terms["total"].detach())
        if not math.isfinite(total):
            raise NonFiniteLossError(
                f"non-finite loss at step {self.global_step}, batch {batch_idx} (pairs {batch['pair_id']}): "
                + ", ".join(f"{k}={v.item():.4g}" for k, v in terms.items()))
        diverged = self.divergence.update(total, self.global_step)
        if diverged:
            raise DivergenceError(diverged + " — " + ", ".join(f"{k}={v.item():.4g}" for k, v in terms.items()))
        bs = batch["pc1"].shape[0]
        for name, value in terms.items():
            self.log(f"train/loss_{name}", value, batch_size=bs, prog_bar=name == "total", sync_dist=True)
        return terms["total"]

    def on_before_optimizer_step(self, optimizer) -> None:
        # Before clipping: how large each network's raw gradient is (a diverging pose path shows here first).
        parts = {"flow": self.model.flow_net, "pose": self.model.pose_net}
        for name, part in parts.items():
            if part is None:
                continue
            norms = [p.grad.detach().norm() for p in part.parameters() if p.grad is not None]
            if norms:
                self.log(f"train/grad_norm_{name}", torch.linalg.vector_norm(torch.stack(norms)), batch_size=1)

    # --- evaluation ----------------------------------------------------------------------------
    def _pair_metrics(self, batch: dict, out) -> list[dict[str, float]]:
        with float32_region(batch["pc1"].device):  # the metrics' products (EPE2D's projection) in float32
            return self._pair_metrics_float32(batch, out)

    def _pair_metrics_float32(self, batch: dict, out) -> list[dict[str, float]]:
        rows = []
        for b in range(batch["pc1"].shape[0]):
            pose_pred = out.pose[b] if self.decomposed and bool(batch["has_pose"][b]) else None
            rows.append(metrics.pair_metrics(
                batch["pc1"][b], out.flow[b], batch["flow"][b],
                proj=batch["proj"][b] if bool(batch["has_proj"][b]) else None,
                pose_pred=pose_pred, pose_gt=batch["pose"][b] if pose_pred is not None else None))
        return rows

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        if not bool(batch["has_flow"].all()):  # unlabelled validation pairs: the self-supervised losses only
            unsupervised = losses.LossWeights(0, 0, 0, self.weights.forward_backward or 1.0,
                                              self.weights.nearest_neighbour or 1.0)
            for name, value in self.loss_terms(batch, unsupervised).items():
                self.log(f"val/loss_{name}", value, batch_size=batch["pc1"].shape[0], sync_dist=True)
            return
        out = self(batch["pc1"], batch["pc2"])
        bs = batch["pc1"].shape[0]
        for row in self._pair_metrics(batch, out):
            for name, value in row.items():
                self.log(f"val/{name}", value, batch_size=1, sync_dist=True, prog_bar=name == "EPE3D")
        if self.weights.supervised:
            with float32_region(batch["pc1"].device):
                epe = losses.end_point_error(out.flow, batch["flow"])
            self.log("val/loss_epe3d", epe, batch_size=bs, sync_dist=True)

    # --- optimisation --------------------------------------------------------------------------
    def configure_optimizers(self):
        train = run_settings(self.config).train
        optimizer = torch.optim.Adam(self.parameters(), lr=train.lr)
        decay = train.lr_decay
        scheduler = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda epoch: step_decay_factor(epoch, decay.start_epoch, decay.every_epochs, decay.factor))
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"}}


def draw_iterations(bounds, seed: int, step: int) -> int:
    """K_t in [lo, hi] for optimiser step ``step``: a function of (seed, step) only."""
    lo, hi = bounds
    return random.Random(seed * 1_000_003 + step).randint(lo, hi)


def init_pose_net(pose_net: torch.nn.Module, kind: str) -> None:
    """``zero``: PyTorch's default init with the last layer at zero, so every refinement step starts at
    ΔT = I (a random regressor moves pc1 by metres and the first steps undo that). ``xavier``: every
    layer Xavier-normal with zero biases, as the authors' code initialises. (--init / --resume overwrite
    either.)"""
    if kind == "zero":
        torch.nn.init.zeros_(pose_net.fc_out.weight)
        torch.nn.init.zeros_(pose_net.fc_out.bias)
    elif kind == "xavier":
        with torch.no_grad():
            for name, param in pose_net.named_parameters():
                if param.dim() == 1:
                    param.zero_()
                    continue
                # Linear (out, in); lattice taps (T, in, out) act as a conv over T taps: fans in·T and out·T.
                fan_in, fan_out = (param.shape[1], param.shape[0]) if param.dim() == 2 else \
                    (param.shape[0] * param.shape[1], param.shape[0] * param.shape[2])
                param.normal_(0.0, math.sqrt(2.0 / (fan_in + fan_out)))
    else:
        raise ValueError(f"pose_init must be zero or xavier, not {kind!r}")


def step_decay_factor(epoch: int, start: int, every: int, factor: float) -> float:
    """The paper's schedule: the initial rate for ``start`` epochs, then x``factor`` every ``every`` epochs."""
    return 1.0 if epoch < start else factor ** (1 + (epoch - start) // every)
