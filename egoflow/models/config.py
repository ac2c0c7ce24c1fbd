"""The architecture table: every channel width of both networks, validated from a model preset.

One row per lattice scale (finest first) gives the scale factor, the DownBCL widths, the UpBCL
widths and, where the scale has a correlation, the CorrBCL widths. The networks are built by
iterating over these rows, and :mod:`egoflow.models.published_layout` derives from the same table
the reference's state-dict names and shapes (for checkpoint import and its checks). The validated table
is frozen and is itself what the networks read: one type per section, so a default exists once.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import Field, PositiveFloat, PositiveInt, field_validator, model_validator

from egoflow.base.errors import ConfigError
from egoflow.base.presets import deep_merge, load_preset, preset_source
from egoflow.base.schema import StrictModel, problem, validate

LATTICE_DIM = 3
ELEVATED = LATTICE_DIM + 1       # el_minus_gr channels fed to every DownBCL / UpBCL
POSE_OUTPUTS = 6                 # translation (3) + Euler sxyz (3)
POOLING_MOMENTS = LATTICE_DIM    # first moments per channel of "moments" pooling: one per coordinate

Variant = Literal["total", "decomposed"]
# How a model numbers its lattice keys (egoflow.lattice.build.TABLES): "auto" hashed on the CPU, sorted
# elsewhere; "hashed" (CPU only) or "sorted" everywhere. Every choice builds the same lattice.
LatticeTables = Literal["auto", "hashed", "sorted"]

Widths = Annotated[tuple[PositiveInt, ...], Field(min_length=1)]
# Pose refinement steps K: the paper evaluates up to 30; each step is a network pass, so a typo such as
# 100000000 would run for days. Every K (config, `fit`/`test`/`predict --iters`, the API) is held to this.
MAX_ITERS = 100
Iters = Annotated[int, Field(ge=1, le=MAX_ITERS)]


class CorrWidths(StrictModel):
    patch: Widths        # patch-correlation convs (first contracts the patch taps)
    out: Widths          # displacement filtering convs (first contracts the displacement taps)


class ScaleRow(StrictModel):
    factor: PositiveFloat                     # lattice scale factor (reference scales_filter_map)
    down: Widths                              # DownBCL widths
    up: tuple[PositiveInt, ...] = ()          # UpBCL widths; [], null or absent where the scale has none (pose)
    corr: Optional[CorrWidths] = None         # CorrBCL at this scale, if any

    @field_validator("up", mode="before")
    @classmethod
    def _none_is_empty(cls, value: Any) -> Any:
        return () if value is None else value


class FlowNetWidths(StrictModel):
    point_mlp: Widths                     # per-point 1x1 convs on the raw coordinates
    scales: Annotated[tuple[ScaleRow, ...], Field(min_length=1)]
    head: Widths                          # per-point layers after the last UpBCL, before the 3 outputs

    @model_validator(mode="after")
    def _check(self) -> "FlowNetWidths":
        factors = [r.factor for r in self.scales]
        if any(b >= a for a, b in zip(factors, factors[1:])):
            raise problem("scales", f"factors must decrease from fine to coarse, got {factors}")
        for i, row in enumerate(self.scales):
            if not row.up:
                raise problem(f"scales[{i}].up", "every HPLFlowNet scale needs UpBCL widths")
        return self

    def down_in(self, s: int) -> int:
        prev = self.point_mlp[-1] if s == 0 else self.scales[s - 1].down[-1]
        return ELEVATED + prev

    def corr_prev(self, s: int) -> int:
        """Channels of the correlation fed forward from scale s-1 (0 if none)."""
        if s == 0 or self.scales[s - 1].corr is None:
            return 0
        return self.scales[s - 1].corr.out[-1]

    def up_in(self, s: int) -> int:
        """Input of the UpBCL at scale s: [el_(s+1), up_(s+1), corr_s, down_s(pc1)], present parts only."""
        row, last = self.scales[s], len(self.scales) - 1
        channels = row.down[-1]
        if s < last:
            channels += ELEVATED + self.scales[s + 1].up[-1]
        if row.corr is not None:
            channels += row.corr.out[-1]
        return channels


class PoseNetWidths(StrictModel):
    point_mlp: Widths
    scales: Annotated[tuple[ScaleRow, ...], Field(min_length=1)]   # DownBCL per scale; a CorrBCL at the last
    fc: Widths                            # hidden fully-connected widths (ReLU + dropout after each)
    dropout: Annotated[float, Field(ge=0, lt=1)] = 0.5
    pooling: Literal["mean", "moments"] = "mean"   # "mean" (the paper) or "moments" (egoflow.models.posenet)

    @model_validator(mode="after")
    def _check(self) -> "PoseNetWidths":
        if self.scales[-1].corr is None or any(r.corr for r in self.scales[:-1]):
            raise problem("scales", "the pose network needs a correlation at its last scale and only there")
        for i, row in enumerate(self.scales):
            if row.up:
                raise problem(f"scales[{i}].up", "the pose network has no UpBCL")
        return self

    def down_in(self, s: int) -> int:
        prev = self.point_mlp[-1] if s == 0 else self.scales[s - 1].down[-1]
        return ELEVATED + prev

    @property
    def pooled(self) -> int:
        """Pooled descriptor: both branches' last DownBCL and the correlation (x 4 with first moments)."""
        channels = 2 * self.scales[-1].down[-1] + self.scales[-1].corr.out[-1]
        return channels * (1 + POOLING_MOMENTS) if self.pooling == "moments" else channels


class ModelConfig(StrictModel):
    """A model preset (configs/model/*.yaml), validated and frozen: variant, refinement steps, lattice mode and
    every width. The networks are built from it as it is."""

    name: str = "custom"
    variant: Variant = "decomposed"
    iters_train: Iters = 1
    iters_eval: Iters = 1
    lattice_mode: Literal["exact", "reference"] = "exact"
    flow: FlowNetWidths
    pose: Optional[PoseNetWidths] = None
    lattice_tables: LatticeTables = "auto"

    @model_validator(mode="after")
    def _check(self) -> "ModelConfig":
        if self.pose is not None:
            factors = [r.factor for r in self.flow.scales]
            if [r.factor for r in self.pose.scales] != factors[:len(self.pose.scales)]:
                raise problem("pose.scales", "factors must be the first scales of flow.scales (one lattice serves both)")
        if self.variant == "decomposed" and self.pose is None:
            raise problem("pose", "variant 'decomposed' needs a 'pose' section")
        return self

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (lists, no tuples: what a checkpoint stores); :func:`load_model_config`
        turns it back into an equal config."""
        return _plain(self.model_dump())

    @property
    def scale_factors(self) -> tuple[float, ...]:
        return tuple(r.factor for r in self.flow.scales)


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def load_model_config(name_or_path: str | dict, *, where: str | None = None, root: str = "",
                      **overrides: Any) -> ModelConfig:
    """A validated model config from a preset name (``paper``, ``w8``, ``small``, ``tiny``), a YAML path or a dict.

    ``overrides`` replace top-level keys (e.g. ``variant="total"``, ``iters_eval=1``) and merge into nested
    sections key by key (``pose={"dropout": 0.0}`` changes the pose dropout alone). Validation errors
    name ``where`` (default: the preset's file) and paths prefixed by ``root`` (``model`` in a run config).
    """
    if isinstance(name_or_path, dict):
        raw, label, name = dict(name_or_path), "model config", "custom"
    else:
        raw, label = load_preset("model", name_or_path), preset_source("model", name_or_path)
        name = Path(str(name_or_path)).stem
    raw = deep_merge({"name": name} | raw, {k: v for k, v in overrides.items() if v is not None})
    where = label if where is None else where
    return validate(ModelConfig, with_scale_factors(raw, where, root), where, root)


def with_scale_factors(raw: dict, where: str, root: str = "") -> dict:
    """``raw`` with every scale's factor written out: a flow row without one takes the factor of its scale in
    the lattice preset that ``lattice:`` names (configs/lattice), and a pose row the factor of its flow row
    (one lattice serves both networks), so the presets give each factor once; a row's own factor stays. A
    stored or resolved table (every factor given, no ``lattice:``) passes unchanged."""
    raw = copy.deepcopy(raw)
    lattice = raw.pop("lattice", None)
    flow = raw.get("flow") if isinstance(raw.get("flow"), dict) else {}
    rows = flow.get("scales") if isinstance(flow.get("scales"), list) else []
    at = f"{root}.flow.scales" if root else "flow.scales"
    if lattice is not None:
        if not isinstance(lattice, str):
            raise ConfigError(f"{where}: {root + '.' if root else ''}lattice: expected a lattice preset name or "
                              f"a YAML path, got {lattice!r}")
        scales = load_preset("lattice", lattice).get("scales")
        source = preset_source("lattice", lattice)
        if not isinstance(scales, list) or len(scales) != len(rows):
            raise ConfigError(f"{where}: {at}: {len(rows)} scales, but {source} lists "
                              f"{len(scales) if isinstance(scales, list) else 'no'} scales")
        for row, scale in zip(rows, scales):
            if isinstance(row, dict) and isinstance(scale, dict):
                row.setdefault("factor", scale.get("scale_factor"))
    pose = raw.get("pose") if isinstance(raw.get("pose"), dict) else {}
    for row, flow_row in zip(pose.get("scales") or (), rows):
        if isinstance(row, dict) and isinstance(flow_row, dict) and "factor" in flow_row:
            row.setdefault("factor", flow_row["factor"])
    return raw
