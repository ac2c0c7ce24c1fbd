"""The state-dict layout of the published checkpoints (laoreja HPLFlowNet, the paper's HPLFlowPoseNet),
derived from the width table.

Names and shapes of every entry a published checkpoint of these widths holds, and which of our modules
each reference module becomes: what checkpoint import checks a file against before loading it.
"""

from __future__ import annotations

from egoflow.models.config import LATTICE_DIM, POSE_OUTPUTS, CorrWidths, FlowNetWidths, ModelConfig, PoseNetWidths

BLUR_TAPS = 15                   # radius-1 neighbourhood of the 3-D permutohedral lattice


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

