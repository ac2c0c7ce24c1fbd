"""Published checkpoints (laoreja HPLFlowNet, the paper's HPLFlowPoseNet) onto our modules.

The reference layout is derived from our architecture table
(:func:`egoflow.models.published_layout.reference_state_dict_shapes`), so the whole checkpoint is checked
at once and every missing, unexpected and mis-shaped key is reported together before anything
is loaded. Each lattice layer converts its own weights (``load_reference_state_dict``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Optional

import torch
from torch import Tensor, nn

from egoflow.checkpoint_io import CheckpointError, check_weights_fit, load_checkpoint, save_checkpoint
from egoflow.models.config import ModelConfig, load_model_config
from egoflow.models.published_layout import flow_reference_modules, pose_reference_modules, reference_state_dict_shapes

DATA_PARALLEL_PREFIX = "module."
POSE_PREFIX = "pose_net."


class CheckpointImportError(CheckpointError):
    """A checkpoint that does not fit the model; the message counts the offending keys of each kind and
    names the first ones (a checkpoint of another architecture has hundreds), the attributes hold all."""

    SHOWN = 8

    def __init__(self, source: str, missing: list[str], unexpected: list[str], misshaped: list[str]):
        self.missing, self.unexpected, self.misshaped = missing, unexpected, misshaped

        def named(keys: list[str]) -> str:
            rest = len(keys) - self.SHOWN
            return ", ".join(keys[:self.SHOWN]) + (f" and {rest} more" if rest > 0 else "")

        parts = [f"{len(keys)} {what}: {named(keys)}" for what, keys in
                 (("missing", missing), ("unexpected", unexpected), ("mis-shaped", misshaped)) if keys]
        super().__init__(f"{source}: state_dict does not fit the model; " + "; ".join(parts))


def strip_data_parallel(sd: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """Remove the ``module.`` prefix a ``DataParallel`` wrapper adds (when every key has it)."""
    if sd and all(k.startswith(DATA_PARALLEL_PREFIX) for k in sd):
        return {k[len(DATA_PARALLEL_PREFIX):]: v for k, v in sd.items()}
    return dict(sd)


def detect_variant(sd: Mapping[str, Tensor]) -> str:
    """``decomposed`` when the checkpoint has a pose network, else ``total`` (HPLFlowNet alone)."""
    return "decomposed" if any(k.startswith(POSE_PREFIX) for k in sd) else "total"


def check_reference_layout(sd: Mapping[str, Tensor], cfg: ModelConfig, source: str = "state_dict") -> None:
    """Raise :class:`CheckpointImportError` unless ``sd`` has exactly the reference keys of ``cfg``.

    The ``*_indices`` buffers (``arange`` helpers without content) must be present and be ``arange``;
    their lengths are not compared against the table, every float tensor's shape is.
    """
    expected = reference_state_dict_shapes(cfg)
    missing = [k for k in expected if k not in sd]
    unexpected = [k for k in sd if k not in expected]
    misshaped = []
    for key, shape in expected.items():
        if key not in sd:
            continue
        value = torch.as_tensor(sd[key])
        if key.endswith("_indices"):
            if value.dim() != 1 or not torch.equal(value.long(), torch.arange(value.numel())):
                misshaped.append(f"{key} (expected an arange index buffer)")
        elif tuple(value.shape) != shape:
            misshaped.append(f"{key} {tuple(value.shape)} != {shape}")
    if missing or unexpected or misshaped:
        raise CheckpointImportError(source, missing, unexpected, misshaped)


def _children(sd: Mapping[str, Tensor], prefix: str) -> dict[str, Tensor]:
    cut = len(prefix) + 1
    return {k[cut:]: torch.as_tensor(v) for k, v in sd.items() if k.startswith(prefix + ".")}


def _load_linear_stack(layers: list[nn.Linear], sd: Mapping[str, Tensor], names: list[str]) -> None:
    """Reference 1x1 Conv1d / Linear weights ``(out, in[, 1])`` into ``nn.Linear`` layers."""
    with torch.no_grad():
        for layer, name in zip(layers, names):
            weight, bias = sd[f"{name}.weight"], sd[f"{name}.bias"]
            layer.weight.copy_(weight.reshape(layer.weight.shape))
            layer.bias.copy_(bias)


def _load_lattice_layers(module: nn.Module, sd: Mapping[str, Tensor], names: dict[str, str]) -> None:
    for ref, ours in names.items():
        target = module.get_submodule(ours)
        if hasattr(target, "load_reference_state_dict"):
            target.load_reference_state_dict(_children(sd, ref))


def load_reference_flow(net: nn.Module, sd: Mapping[str, Tensor]) -> None:
    """Reference HPLFlowNet weights (prefix removed) into an :class:`~egoflow.models.hplflownet.HPLFlowNet`."""
    w = net.widths
    _load_linear_stack(list(net.point_mlp.layers), sd,
                       [f"conv1.{i}.composed_module.0" for i in range(len(w.point_mlp))])
    _load_lattice_layers(net, sd, flow_reference_modules(w))
    head = [f"conv{i + 2}.composed_module.0" for i in range(len(w.head))]
    _load_linear_stack([*net.head.layers, net.head_out], sd, head + [f"conv{len(w.head) + 2}"])


def load_reference_pose(net: nn.Module, sd: Mapping[str, Tensor]) -> None:
    """Reference PoseNet weights (prefix removed) into a :class:`~egoflow.models.posenet.PoseNet`."""
    w = net.widths
    _load_linear_stack(list(net.point_mlp.layers), sd,
                       [f"conv_block.{i}.composed_module.0" for i in range(len(w.point_mlp))])
    _load_lattice_layers(net, sd, pose_reference_modules(w))
    _load_linear_stack([*net.fc, net.fc_out], sd, [f"pose_regressor.{3 * i + 1}" for i in range(len(w.fc) + 1)])


def load_reference_model(model: nn.Module, sd: Mapping[str, Tensor], source: str = "state_dict") -> None:
    """A whole reference checkpoint's state dict into an :class:`~egoflow.models.egoflow_net.EgoFlowNet`, strictly."""
    sd = strip_data_parallel(sd)
    check_reference_layout(sd, model.config, source)
    load_reference_flow(model.flow_net, {k: v for k, v in sd.items() if not k.startswith(POSE_PREFIX)})
    if model.pose_net is not None:
        load_reference_pose(model.pose_net, _children(sd, POSE_PREFIX.rstrip(".")))


def read_reference_checkpoint(path: Path, *, trusted: bool = False) -> dict[str, Tensor]:
    """The ``state_dict`` of a reference ``.pth.tar`` (a dict with ``state_dict``, or a bare state dict)."""
    payload = load_checkpoint(path, trust=trusted)
    if "egoflow_config" in payload or "config" in (payload.get("hyper_parameters") or {}):
        raise CheckpointError(f"{path}: already an egoflow checkpoint (of `egoflow fit` or `egoflow "
                              "import-checkpoint`): give it to test, predict or fit --init as it is")
    sd = payload.get("state_dict", payload)
    if not isinstance(sd, dict) or not sd or not all(isinstance(v, Tensor) for v in sd.values()):
        raise CheckpointError(f"{path}: expected a dict with a 'state_dict' of tensors (the reference's layout)")
    return sd


def import_checkpoint(source: Path, output: Path, cfg: ModelConfig, *, trusted: bool = False,
                      state_dict: Optional[Mapping[str, Tensor]] = None) -> nn.Module:
    """Convert ``source`` (reference layout) into our checkpoint at ``output``; returns the loaded model.

    The output is ``{"state_dict": <our names>, "egoflow_config": cfg.to_dict(), "source": ...}``,
    written to a temporary file and renamed into place, so a failure leaves no partial file.
    ``state_dict``: the source's state dict, if already read.
    """
    from egoflow.models.egoflow_net import EgoFlowNet  # the networks are only needed once the layout checks out

    if state_dict is None:
        state_dict = read_reference_checkpoint(source, trusted=trusted)
    sd = strip_data_parallel(state_dict)
    check_reference_layout(sd, cfg, str(source))
    model = EgoFlowNet(cfg)
    load_reference_model(model, sd, str(source))
    save_checkpoint({"state_dict": model.state_dict(), "egoflow_config": cfg.to_dict(), "source": str(source)},
                    output)
    return model


def import_published(source: Path, output: Path, model: str | Path = "paper", *, variant: Optional[str] = None,
                     iters_train: Optional[int] = None, iters_eval: Optional[int] = None,
                     trusted: bool = False) -> tuple[nn.Module, ModelConfig, int]:
    """``egoflow import-checkpoint``: read ``source``, take its variant (a contradicting ``variant`` is an
    error), build ``model``'s widths and convert; returns the model, its config and the tensors mapped."""
    if Path(output).exists() and Path(output).resolve() == Path(source).resolve():
        raise CheckpointError(f"{output}: refusing to overwrite the source checkpoint")
    sd = read_reference_checkpoint(source, trusted=trusted)
    found = resolve_variant(sd, variant, str(source))
    cfg = load_model_config(model, variant=found, iters_train=iters_train, iters_eval=iters_eval)
    return import_checkpoint(source, output, cfg, state_dict=sd), cfg, len(sd)


def resolve_variant(sd: Mapping[str, Tensor], requested: Optional[str], source: str) -> str:
    """The checkpoint's variant; a requested one that contradicts it is an error naming the file."""
    found = detect_variant(strip_data_parallel(sd))
    if requested is not None and requested != found:
        raise CheckpointError(f"{source}: checkpoint holds a '{found}' model"
                         f"{' (no pose_net.* keys)' if found == 'total' else ' (it has pose_net.* keys)'}, "
                         f"not '{requested}'")
    return found


def load_imported(path: Path, *, map_location: str = "cpu") -> nn.Module:
    """An :class:`~egoflow.models.egoflow_net.EgoFlowNet` from a checkpoint written by :func:`import_checkpoint`."""
    return imported_network(load_checkpoint(path, map_location=map_location), path)


def imported_network(payload: dict, path: str | os.PathLike) -> nn.Module:
    """The :class:`~egoflow.models.egoflow_net.EgoFlowNet` of an already read :func:`import_checkpoint` file
    ``path``."""
    from egoflow.models.egoflow_net import EgoFlowNet

    if "state_dict" not in payload or "egoflow_config" not in payload:
        raise CheckpointError(f"{path}: not an egoflow checkpoint (expected 'state_dict' and 'egoflow_config')")
    model = EgoFlowNet(load_model_config(payload["egoflow_config"], where=f"{path}: egoflow_config"))
    check_weights_fit(model, payload["state_dict"], path, "the model its egoflow_config describes")
    model.load_state_dict(payload["state_dict"])
    return model
