"""The architecture table: every channel width of both networks, validated from a model preset.

One row per lattice scale (finest first) gives the scale factor, the DownBCL widths, the UpBCL
widths and, where the scale has a correlation, the CorrBCL widths. The networks are built by
iterating over these rows, and :mod:`egoflow.models.published_layout` derives from the same table
the reference's state-dict names and shapes (for checkpoint import and its checks).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import Field, PositiveFloat, PositiveInt, model_validator

from egoflow_base.presets import deep_merge, load_preset, preset_source
from egoflow_base.schema import StrictModel, problem, validate

LATTICE_DIM = 3
ELEVATED = LATTICE_DIM + 1       # el_minus_gr channels fed to every DownBCL / UpBCL
POSE_OUTPUTS = 6                 # translation (3) + Euler sxyz (3)
POOLING_MOMENTS = LATTICE_DIM    # first moments per channel of "moments" pooling: one per coordinate

Variant = Literal["total", "decomposed"]
# How a model numbers its lattice keys (egoflow.lattice.build.TABLES): "auto" hashed on the CPU, sorted
# elsewhere; "hashed" (CPU only) or "sorted" everywhere. Every choice builds the same lattice.
LatticeTables = Literal["auto", "hashed", "sorted"]


@dataclass(frozen=True)
class CorrWidths:
    patch: tuple[int, ...]       # patch-correlation convs (first contracts the patch taps)
    out: tuple[int, ...]         # displacement filtering convs (first contracts the displacement taps)


@dataclass(frozen=True)
class ScaleRow:
    factor: float                         # lattice scale factor (reference scales_filter_map)
    down: tuple[int, ...]                 # DownBCL widths
    up: tuple[int, ...] = ()              # UpBCL widths (HPLFlowNet only)
    corr: Optional[CorrWidths] = None     # CorrBCL at this scale, if any


@dataclass(frozen=True)
class FlowNetWidths:
    point_mlp: tuple[int, ...]            # per-point 1x1 convs on the raw coordinates
    scales: tuple[ScaleRow, ...]
    head: tuple[int, ...]                 # per-point layers after the last UpBCL, before the 3 outputs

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


@dataclass(frozen=True)
class PoseNetWidths:
    point_mlp: tuple[int, ...]
    scales: tuple[ScaleRow, ...]          # DownBCL per scale; a CorrBCL at the last one
    fc: tuple[int, ...]                   # hidden fully-connected widths (ReLU + dropout after each)
    dropout: float
    pooling: str = "mean"                 # "mean" (the paper) or "moments" (egoflow.models.posenet)

    def down_in(self, s: int) -> int:
        prev = self.point_mlp[-1] if s == 0 else self.scales[s - 1].down[-1]
        return ELEVATED + prev

    @property
    def pooled(self) -> int:
        """Pooled descriptor: both branches' last DownBCL and the correlation (x 4 with first moments)."""
        channels = 2 * self.scales[-1].down[-1] + self.scales[-1].corr.out[-1]
        return channels * (1 + POOLING_MOMENTS) if self.pooling == "moments" else channels


@dataclass(frozen=True)
class ModelConfig:
    name: str
    variant: Variant
    iters_train: int
    iters_eval: int
    lattice_mode: str
    flow: FlowNetWidths
    pose: Optional[PoseNetWidths] = None
    lattice_tables: LatticeTables = "auto"

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (lists, no tuples: what a checkpoint stores); :func:`load_model_config`
        turns it back into an equal config."""
        return _plain(asdict(self))

    @property
    def scale_factors(self) -> tuple[float, ...]:
        return tuple(r.factor for r in self.flow.scales)


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


# --- the validated model table (a model preset YAML) --------------------------------------------------

Widths = Annotated[list[PositiveInt], Field(min_length=1)]
# Pose refinement steps K: the paper evaluates up to 30; each step is a network pass, so a typo such as
# 100000000 would run for days. Every K (config, `fit`/`test`/`predict --iters`, the API) is held to this.
MAX_ITERS = 100
Iters = Annotated[int, Field(ge=1, le=MAX_ITERS)]


class CorrTable(StrictModel):
    patch: Widths        # patch-correlation convs
    out: Widths          # displacement filtering convs

    def widths(self) -> CorrWidths:
        return CorrWidths(tuple(self.patch), tuple(self.out))


class ScaleTableRow(StrictModel):
    factor: PositiveFloat
    down: Widths
    up: Optional[list[PositiveInt]] = None     # [] or absent where the scale has none (the pose network)
    corr: Optional[CorrTable] = None

    def widths(self) -> ScaleRow:
        return ScaleRow(float(self.factor), tuple(self.down), tuple(self.up or ()),
                        self.corr.widths() if self.corr else None)


class FlowTable(StrictModel):
    point_mlp: Widths
    scales: Annotated[list[ScaleTableRow], Field(min_length=1)]
    head: Widths

    @model_validator(mode="after")
    def _check(self) -> "FlowTable":
        factors = [r.factor for r in self.scales]
        if any(b >= a for a, b in zip(factors, factors[1:])):
            raise problem("scales", f"factors must decrease from fine to coarse, got {factors}")
        for i, row in enumerate(self.scales):
            if not row.up:
                raise problem(f"scales[{i}].up", "every HPLFlowNet scale needs UpBCL widths")
        return self

    def widths(self) -> FlowNetWidths:
        return FlowNetWidths(tuple(self.point_mlp), tuple(r.widths() for r in self.scales), tuple(self.head))


class PoseTable(StrictModel):
    point_mlp: Widths
    scales: Annotated[list[ScaleTableRow], Field(min_length=1)]
    fc: Widths
    dropout: Annotated[float, Field(ge=0, lt=1)] = 0.5
    pooling: Literal["mean", "moments"] = "mean"

    @model_validator(mode="after")
    def _check(self) -> "PoseTable":
        if self.scales[-1].corr is None or any(r.corr for r in self.scales[:-1]):
            raise problem("scales", "the pose network needs a correlation at its last scale and only there")
        for i, row in enumerate(self.scales):
            if row.up:
                raise problem(f"scales[{i}].up", "the pose network has no UpBCL")
        return self

    def widths(self) -> PoseNetWidths:
        return PoseNetWidths(tuple(self.point_mlp), tuple(r.widths() for r in self.scales), tuple(self.fc),
                             float(self.dropout), self.pooling)


class ModelTable(StrictModel):
    """A model preset (configs/model/*.yaml): variant, refinement steps, lattice mode and every width."""

    name: str = "custom"
    variant: Variant = "decomposed"
    iters_train: Iters = 1
    iters_eval: Iters = 1
    lattice_mode: Literal["exact", "reference"] = "exact"
    lattice_tables: LatticeTables = "auto"
    flow: FlowTable
    pose: Optional[PoseTable] = None

    @model_validator(mode="after")
    def _check(self) -> "ModelTable":
        if self.pose is not None:
            factors = [r.factor for r in self.flow.scales]
            if [r.factor for r in self.pose.scales] != factors[:len(self.pose.scales)]:
                raise problem("pose.scales", "factors must be the first scales of flow.scales (one lattice serves both)")
        if self.variant == "decomposed" and self.pose is None:
            raise problem("pose", "variant 'decomposed' needs a 'pose' section")
        return self

    def widths(self) -> ModelConfig:
        """The frozen tables the networks are built from."""
        return ModelConfig(name=self.name, variant=self.variant, iters_train=self.iters_train,
                           iters_eval=self.iters_eval, lattice_mode=self.lattice_mode, flow=self.flow.widths(),
                           pose=self.pose.widths() if self.pose else None, lattice_tables=self.lattice_tables)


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
    return validate(ModelTable, raw, label if where is None else where, root).widths()
