"""The run configuration's ``data`` section: sampling, the depth cut and HPLFlowNet's augmentation (the run
schema, egoflow.training.config, takes it whole). Below training, so that evaluation and the API read it: the
samplers (egoflow.data.dataset, egoflow.data.augment) take these validated, frozen objects and hold no
defaults of their own. The depth cut's value is the published protocol's (egoflow.base.protocol), which prep
shares."""

from __future__ import annotations

from typing import Annotated, Optional

from pydantic import Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, model_validator

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.base.schema import Seed, StrictModel, problem, validate


class AugmentSchema(StrictModel):
    """HPLFlowNet's augmentation, as egoflow.data.augment applies it."""

    rotation_deg: NonNegativeFloat = 10.0    # |yaw| of the joint rotation (HPLFlowNet: 0.1745 rad)
    shift: NonNegativeFloat = 1.0            # joint translation, uniform in [-shift, shift]^3 (m)
    scale_low: PositiveFloat = 0.95          # per-axis joint scaling; never for decomposed models
    scale_high: PositiveFloat = 1.05
    pc2_shift: NonNegativeFloat = 0.3        # extra translation of pc2 alone
    jitter_sigma: NonNegativeFloat = 0.01    # per-point Gaussian noise (m) before clipping
    jitter_clip: NonNegativeFloat = 0.0      # noise clipped to [-clip, clip]: 0 (published) = no jitter

    @model_validator(mode="after")
    def _check(self) -> "AugmentSchema":
        if self.scale_low > self.scale_high:
            raise problem("scale_low", f"must not exceed scale_high ({self.scale_low} > {self.scale_high})")
        return self


# Training draws num_points per cloud, repeating points of a smaller cloud so that batches stack: a typo such
# as 1000000000 would fill memory before the first step. The paper trains on 8192; a whole frame holds ~300k.
MAX_TRAIN_POINTS = 2 ** 20


class DataConfig(StrictModel):
    # per cloud in training (with replacement when a pair has fewer)
    num_points: Annotated[int, Field(gt=0, le=MAX_TRAIN_POINTS)] = 8192
    # The published evaluation: 8192 points per cloud, pc1 and pc2 sampled independently after the depth
    # cut. null = every point of a pair (evaluated at batch size 1).
    eval_num_points: Optional[PositiveInt] = 8192
    eval_seed: Seed = 0                      # seed of the evaluation sampling
    max_depth: PositiveFloat = MAX_DEPTH_M   # keep points nearer than this (m), in training and evaluation
    stride: PositiveInt = 4                  # train on every stride-th pair (the paper: every 4th)
    num_workers: NonNegativeInt = 2
    augment: Optional[AugmentSchema] = AugmentSchema()   # null: no augmentation


def evaluation_max_depth(stored: Optional[dict], where: str = "stored config") -> float:
    """The depth cut an evaluation of a checkpoint uses: the ``data.max_depth`` of its stored run config (the
    cut it was trained and validated at; the schema's default where the section lacks it). A baseline or an
    imported published checkpoint (``stored`` None) is scored at the schema's default, the published
    protocol's; a pair file's recorded ``max_depth`` attribute is what its prep kept, not an evaluation
    protocol, so it is not read."""
    data = (stored or {}).get("data") or {}
    return validate(DataConfig, data, where, "data").max_depth
