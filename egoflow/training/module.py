"""The LightningModule: the paper's losses per training mode on top of an EgoFlow network."""

from __future__ import annotations

from typing import Any, Optional

import lightning as L
import torch
from torch import Tensor

from egoflow import geometry, losses, metrics
from egoflow.data.dataset import UnlabelledDataError
from egoflow.errors import EgoflowError


class NonFiniteLossError(EgoflowError, RuntimeError):
    """Raised instead of silently skipping a batch whose loss is NaN or infinite."""


class EgoFlowModule(L.LightningModule):
    """Trains ``model`` (total-flow or decomposed) with the weights of ``mode`` (full, hybrid, self).

    ``config`` is the whole resolved run configuration; it is saved in every checkpoint
    (``hparams``) so a checkpoint rebuilds its model without the YAML it came from.
    """

    def __init__(self, config: dict[str, Any]):
        super().__init__()
        self.save_hyperparameters({"config": config})
        from egoflow.models import build_model  # late import: the model registry pulls in the lattice code

        self.config = config
        self.model = build_model(config["model"])
        train = config["train"]
        self.weights = losses.LossWeights(**{**vars(losses.MODE_WEIGHTS[train["mode"]]),
                                             **train.get("loss_weights", {})})
        self.decomposed = config["model"].get("variant", "decomposed") != "total"
        if self.decomposed and train.get("zero_init_pose", True):
            # Start every refinement step at ΔT = I: a randomly initialised regressor moves pc1 by metres
            # and the first steps are then spent undoing that. (--init / --resume overwrite this.)
            torch.nn.init.zeros_(self.model.pose_net.fc_out.weight)
            torch.nn.init.zeros_(self.model.pose_net.fc_out.bias)

    # --- forward -------------------------------------------------------------------------------
    def forward(self, pc1: Tensor, pc2: Tensor, iters: Optional[int] = None):
        return self.model(pc1, pc2, iters=iters)

    # --- losses --------------------------------------------------------------------------------
    def _losses(self, batch: dict, w: Optional[losses.LossWeights] = None) -> dict[str, Tensor]:
        w = w or self.weights
        if w.supervised and not bool(batch["has_flow"].all()):
            missing = [p for p, f in zip(batch["pair_id"], batch["has_flow"]) if not f]
            raise UnlabelledDataError(f"mode {self.config['train']['mode']!r} needs ground-truth flow, but pairs "
                                      f"{missing} have none: train unlabelled data with --mode self")
        out = self(batch["pc1"], batch["pc2"])
        terms: dict[str, Tensor] = {}
        has_pose = bool(batch["has_pose"].all())
        if w.epe3d > 0:
            terms["epe3d"] = losses.end_point_error(out.flow, batch["flow"])
        if self.decomposed and has_pose and w.nonrigid > 0:
            terms["nonrigid"] = losses.end_point_error(out.flow_nonrigid, batch["flow_nonrigid"])
        if self.decomposed and has_pose and w.rigid > 0:
            euler_gt = geometry.matrix_to_euler(batch["pose"][:, :3, :3])
            terms["rigid"] = losses.rigid_loss(out.euler, out.translation, euler_gt, batch["pose"][:, :3, 3],
                                               w.rotation)
        if w.self_supervised:
            warped = batch["pc1"] + out.flow
            nearest = losses.nearest_neighbours(warped, batch["pc2"])
            terms["nearest_neighbour"] = losses.nearest_neighbour_loss(warped, nearest)
            anchor = losses.anchor_points(warped, nearest)
            backward = self(anchor, batch["pc1"]).flow
            terms["forward_backward"] = losses.cycle_loss(batch["pc1"], anchor, backward)
        weight_of = {"epe3d": w.epe3d, "nonrigid": w.nonrigid, "rigid": w.rigid,
                     "nearest_neighbour": w.nearest_neighbour, "forward_backward": w.forward_backward}
        terms["total"] = sum(weight_of[k] * v for k, v in terms.items())
        return terms

    def training_step(self, batch: dict, batch_idx: int) -> Tensor:
        terms = self._losses(batch)
        if not torch.isfinite(terms["total"]):
            raise NonFiniteLossError(
                f"non-finite loss at step {self.global_step}, batch {batch_idx} (pairs {batch['pair_id']}): "
                + ", ".join(f"{k}={v.item():.4g}" for k, v in terms.items()))
        bs = batch["pc1"].shape[0]
        for name, value in terms.items():
            self.log(f"train/loss_{name}", value, batch_size=bs, prog_bar=name == "total", sync_dist=True)
        return terms["total"]

    # --- evaluation ----------------------------------------------------------------------------
    def _pair_metrics(self, batch: dict, out) -> list[dict[str, float]]:
        rows = []
        for b in range(batch["pc1"].shape[0]):
            pose_pred = out.pose[b] if self.decomposed and bool(batch["has_pose"][b]) else None
            rows.append(metrics.pair_metrics(
                batch["pc1"][b], out.flow[b], batch["flow"][b], proj=batch["proj"][b],
                pose_pred=pose_pred, pose_gt=batch["pose"][b] if pose_pred is not None else None))
        return rows

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        if not bool(batch["has_flow"].all()):  # unlabelled validation pairs: the self-supervised losses only
            unsupervised = losses.LossWeights(0, 0, 0, self.weights.forward_backward or 1.0,
                                              self.weights.nearest_neighbour or 1.0)
            for name, value in self._losses(batch, unsupervised).items():
                self.log(f"val/loss_{name}", value, batch_size=batch["pc1"].shape[0], sync_dist=True)
            return
        out = self(batch["pc1"], batch["pc2"])
        bs = batch["pc1"].shape[0]
        for row in self._pair_metrics(batch, out):
            for name, value in row.items():
                self.log(f"val/{name}", value, batch_size=1, sync_dist=True, prog_bar=name == "EPE3D")
        if self.weights.supervised:
            self.log("val/loss_epe3d", losses.end_point_error(out.flow, batch["flow"]), batch_size=bs,
                     sync_dist=True)

    # --- optimisation --------------------------------------------------------------------------
    def configure_optimizers(self):
        train = self.config["train"]
        optimizer = torch.optim.Adam(self.parameters(), lr=float(train.get("lr", 1e-4)))
        decay = train.get("lr_decay", {"start_epoch": 85, "every_epochs": 35, "factor": 0.7})
        start, every, factor = int(decay["start_epoch"]), int(decay["every_epochs"]), float(decay["factor"])
        scheduler = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda epoch: step_decay_factor(epoch, start, every, factor))
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"}}


def step_decay_factor(epoch: int, start: int, every: int, factor: float) -> float:
    """The paper's schedule: the initial rate for ``start`` epochs, then x``factor`` every ``every`` epochs."""
    return 1.0 if epoch < start else factor ** (1 + (epoch - start) // every)
