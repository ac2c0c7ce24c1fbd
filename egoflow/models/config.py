"""The architecture table: every channel width of both networks, validated from a model preset.

One row per lattice scale (finest first) gives the scale factor, the DownBCL widths, the UpBCL
widths and, where the scale has a correlation, the CorrBCL widths. The networks are built by
iterating over these rows, and :func:`reference_state_dict_shapes` derives from the same table
the reference's state-dict names and shapes (for checkpoint import and its checks).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import Field, PositiveFloat, PositiveInt, model_validator

from base.presets import load_preset, preset_source
from base.schema import StrictModel, problem, validate

LATTICE_DIM = 3
ELEVATED = LATTICE_DIM + 1       # el_minus_gr channels fed to every DownBCL / UpBCL
BLUR_TAPS = 15                   # radius-1 neighbourhood of the 3-D permutohedral lattice
POSE_OUTPUTS = 6                 # translation (3) + Euler sxyz (3)

Variant = Literal["total", "decomposed"]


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

    def down_in(self, s: int) -> int:
        prev = self.point_mlp[-1] if s == 0 else self.scales[s - 1].down[-1]
        return ELEVATED + prev

    @property
    def pooled(self) -> int:
        """Pooled descriptor: both branches' last DownBCL and the correlation."""
        return 2 * self.scales[-1].down[-1] + self.scales[-1].corr.out[-1]


@dataclass(frozen=True)
class ModelConfig:
    name: str
    variant: Variant
    iters_train: int
    iters_eval: int
    lattice_mode: str
    flow: FlowNetWidths
    pose: Optional[PoseNetWidths] = None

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
                             float(self.dropout))


class ModelTable(StrictModel):
    """A model preset (configs/model/*.yaml): variant, refinement steps, lattice mode and every width."""

    name: str = "custom"
    variant: Variant = "decomposed"
    iters_train: PositiveInt = 1
    iters_eval: PositiveInt = 1
    lattice_mode: Literal["exact", "reference"] = "exact"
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
                           pose=self.pose.widths() if self.pose else None)


def load_model_config(name_or_path: str | dict, *, where: str | None = None, root: str = "",
                      **overrides: Any) -> ModelConfig:
    """A validated model config from a preset name (``paper``, ``w8``, ``small``, ``tiny``), a YAML path or a dict.

    ``overrides`` replace top-level keys (e.g. ``variant="total"``, ``iters_eval=1``). Validation errors
    name ``where`` (default: the preset's file) and paths prefixed by ``root`` (``model`` in a run config).
    """
    if isinstance(name_or_path, dict):
        raw, label, name = dict(name_or_path), "model config", "custom"
    else:
        raw, label = load_preset("model", name_or_path), preset_source("model", name_or_path)
        name = Path(str(name_or_path)).stem
    raw = {"name": name} | raw | {k: v for k, v in overrides.items() if v is not None}
    return validate(ModelTable, raw, label if where is None else where, root).widths()


# --- the reference's state-dict layout, derived from the table ------------------------------------

def _stack(prefix: str, widths: tuple[int, ...], c_in: int, first_kernel: tuple[int, ...],
           kernel: tuple[int, ...], *, last_activated: bool) -> dict[str, tuple[int, ...]]:
    """A conv stack as the reference names it: an activated layer is ``i.composed_module.0``, a plain one ``i``."""
    out = {}
    for i, w in enumerate(widths):
        plain = i == len(widths) - 1 and not last_activated
        name = f"{prefix}.{i}" if plain else f"{prefix}.{i}.composed_module.0"
        out[f"{name}.weight"] = (w, c_in, *(first_kernel if i == 0 else kernel))
        out[f"{name}.bias"] = (w,)
        c_in = w
    return out


def _point_mlp(prefix: str, widths: tuple[int, ...]) -> dict[str, tuple[int, ...]]:
    return _stack(prefix, widths, LATTICE_DIM, (1,), (1,), last_activated=True)


def _blur(prefix: str, widths: tuple[int, ...], c_in: int) -> dict[str, tuple[int, ...]]:
    return _stack(f"{prefix}.blur_conv", widths, c_in, (BLUR_TAPS, 1), (1, 1), last_activated=False)


def _down(prefix: str, widths: tuple[int, ...], c_in: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.feat_indices": (c_in,)} | _blur(prefix, widths, c_in)


def _up(prefix: str, widths: tuple[int, ...], c_in: int) -> dict[str, tuple[int, ...]]:
    return ({f"{prefix}.bias": (widths[-1],), f"{prefix}.feat_indices": (c_in,),
             f"{prefix}.out_indices": (widths[-1],)} | _blur(prefix, widths, c_in))


def _corr(prefix: str, corr: CorrWidths, feat: int, prev: int) -> dict[str, tuple[int, ...]]:
    out = {f"{prefix}.feat_indices": (feat,)}
    if prev:
        out[f"{prefix}.feat1_indices"] = (prev + feat,)
    out[f"{prefix}.out_indices"] = (corr.out[-1],)
    # Every patch-correlation layer is activated; the displacement stack's last one is not.
    out |= _stack(f"{prefix}.corr_conv", corr.patch, prev + 2 * feat, (1, BLUR_TAPS, 1), (1, 1, 1),
                  last_activated=True)
    return out | _blur(prefix, corr.out, corr.patch[-1])


def flow_reference_modules(w: FlowNetWidths) -> dict[str, str]:
    """Reference module name -> ours, for HPLFlowNet (bcnK = DownBCL of scale K-1, bcnK_ its UpBCL,
    corrK the K-th correlation counted from the finest scale that has one)."""
    names = {"conv1": "point_mlp"}
    corr_index = 0
    for s, row in enumerate(w.scales):
        names[f"bcn{s + 1}"] = f"down.{s}"
        names[f"bcn{s + 1}_"] = f"up.{s}"
        if row.corr is not None:
            corr_index += 1
            names[f"corr{corr_index}"] = f"corr.{s}"
    for i in range(len(w.head)):
        names[f"conv{i + 2}"] = f"head.layers.{i}"
    names[f"conv{len(w.head) + 2}"] = "head_out"
    return names


def flow_reference_shapes(w: FlowNetWidths, prefix: str = "") -> dict[str, tuple[int, ...]]:
    """Every state-dict entry of the reference HPLFlowNet built with these widths: name -> shape."""
    shapes = _point_mlp(f"{prefix}conv1", w.point_mlp)
    corr_index = 0
    for s, row in enumerate(w.scales):
        shapes |= _down(f"{prefix}bcn{s + 1}", row.down, w.down_in(s))
        shapes |= _up(f"{prefix}bcn{s + 1}_", row.up, w.up_in(s))
        if row.corr is not None:
            corr_index += 1
            shapes |= _corr(f"{prefix}corr{corr_index}", row.corr, row.down[-1], w.corr_prev(s))
    c_in = w.scales[0].up[-1]
    for i, width in enumerate(w.head):
        shapes[f"{prefix}conv{i + 2}.composed_module.0.weight"] = (width, c_in, 1)
        shapes[f"{prefix}conv{i + 2}.composed_module.0.bias"] = (width,)
        c_in = width
    shapes[f"{prefix}conv{len(w.head) + 2}.weight"] = (3, c_in, 1)
    shapes[f"{prefix}conv{len(w.head) + 2}.bias"] = (3,)
    return shapes


def pose_reference_modules(w: PoseNetWidths) -> dict[str, str]:
    names = {"conv_block": "point_mlp", "corr1": f"corr.{len(w.scales) - 1}"}
    names |= {f"bcn{s + 1}": f"down.{s}" for s in range(len(w.scales))}
    names |= {f"pose_regressor.{3 * i + 1}": f"fc.{i}" for i in range(len(w.fc))}
    names[f"pose_regressor.{3 * len(w.fc) + 1}"] = "fc_out"
    return names


def pose_reference_shapes(w: PoseNetWidths, prefix: str = "") -> dict[str, tuple[int, ...]]:
    """Every state-dict entry of the reference PoseNet built with these widths: name -> shape."""
    shapes = _point_mlp(f"{prefix}conv_block", w.point_mlp)
    for s, row in enumerate(w.scales):
        shapes |= _down(f"{prefix}bcn{s + 1}", row.down, w.down_in(s))
    last = w.scales[-1]
    shapes |= _corr(f"{prefix}corr1", last.corr, last.down[-1], 0)
    c_in = w.pooled
    # The reference's regressor is a Sequential whose Linear layers sit at 1, 4, 7, ...
    for i, width in enumerate((*w.fc, POSE_OUTPUTS)):
        shapes[f"{prefix}pose_regressor.{3 * i + 1}.weight"] = (width, c_in)
        shapes[f"{prefix}pose_regressor.{3 * i + 1}.bias"] = (width,)
        c_in = width
    return shapes


def reference_state_dict_shapes(cfg: ModelConfig) -> dict[str, tuple[int, ...]]:
    """The reference checkpoint layout of a whole model (HPLFlowNet, plus ``pose_net.*`` when decomposed)."""
    shapes = flow_reference_shapes(cfg.flow)
    if cfg.variant == "decomposed":
        shapes |= pose_reference_shapes(cfg.pose, "pose_net.")
    return shapes

