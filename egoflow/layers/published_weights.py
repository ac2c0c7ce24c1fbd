"""Loading reference (laoreja/HPLFlowNet) BCL state dicts into our layers.

The reference stores a lattice convolution as Conv2d/Conv3d weights ``(out, in, T, 1)`` /
``(out, in, 1, T, 1)`` and 1x1 convolutions as ``(out, in, 1, 1[, 1])``; a layer followed by an
activation is named ``<stack>.<i>.composed_module.0.*``, one without ``<stack>.<i>.*``. Its
``*_indices`` buffers are ``arange(n)`` helpers with no content: we check their length only.
"""

from __future__ import annotations

from typing import Mapping

import torch
from torch import Tensor, nn

from egoflow.base.errors import EgoflowError


class ReferenceStateDictError(EgoflowError, ValueError):
    """A reference state dict does not fit the layer: lists every missing, unexpected and mis-shaped key."""

    def __init__(self, missing: list[str], unexpected: list[str], misshaped: list[str]):
        self.missing, self.unexpected, self.misshaped = missing, unexpected, misshaped
        parts = [f"{name}: {', '.join(keys)}" for name, keys in
                 (("missing", missing), ("unexpected", unexpected), ("mis-shaped", misshaped)) if keys]
        super().__init__("reference state dict does not fit: " + "; ".join(parts))


def tap_weight_from_reference(weight: Tensor) -> Tensor:
    """``(out, in, T, 1)`` or ``(out, in, 1, T, 1)`` -> our ``(T, in, out)``."""
    return weight.reshape(weight.shape[0], weight.shape[1], -1).permute(2, 1, 0).contiguous()


def pointwise_weight_from_reference(weight: Tensor) -> Tensor:
    """``(out, in, 1, 1[, 1])`` -> ``nn.Linear`` weight ``(out, in)``."""
    return weight.reshape(weight.shape[0], weight.shape[1]).contiguous()


def _reference_layer_name(prefix: str, index: int, activated: bool) -> str:
    return f"{prefix}.{index}.composed_module.0" if activated else f"{prefix}.{index}"


def reference_stack_shapes(stack: nn.Module, prefix: str, ours: str) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Reference key -> (our parameter name, expected reference shape) for one
    :class:`~egoflow.layers.bcl.TapStack` (typed as a module: bcl imports this one)."""
    taps, in_channels, width = stack.tap_weight.shape
    ref_tap_shape = (width, in_channels, taps, 1) if stack.reference_ndim == 4 else (width, in_channels, 1, taps, 1)
    ones = (1,) * (stack.reference_ndim - 2)
    layer0 = _reference_layer_name(prefix, 0, stack.is_activated(0))
    table = {f"{layer0}.weight": (f"{ours}.tap_weight", ref_tap_shape),
             f"{layer0}.bias": (f"{ours}.tap_bias", (width,))}
    for i, linear in enumerate(stack.mixes, start=1):
        name = _reference_layer_name(prefix, i, stack.is_activated(i))
        table[f"{name}.weight"] = (f"{ours}.mixes.{i - 1}.weight", (linear.out_features, linear.in_features) + ones)
        table[f"{name}.bias"] = (f"{ours}.mixes.{i - 1}.bias", (linear.out_features,))
    return table


def load_reference(module: nn.Module, sd: Mapping[str, Tensor],
                   parameters: dict[str, tuple[str, tuple[int, ...]]],
                   index_buffers: dict[str, int], *, strict: bool = True) -> None:
    """Convert and load ``sd`` into ``module``; raise ReferenceStateDictError listing every mismatch.

    ``parameters``: reference key -> (our name, reference shape); ``index_buffers``: reference
    ``*_indices`` key -> expected length. Mis-shaped keys always raise; missing and unexpected
    ones only when ``strict``.
    """
    missing = [k for k in list(parameters) + list(index_buffers) if k not in sd]
    unexpected = [k for k in sd if k not in parameters and k not in index_buffers]
    misshaped = [f"{k} {tuple(sd[k].shape)} != {shape}" for k, (_, shape) in parameters.items()
                 if k in sd and tuple(sd[k].shape) != shape]
    misshaped += [f"{k} {tuple(sd[k].shape)} != ({n},)" for k, n in index_buffers.items()
                  if k in sd and tuple(sd[k].shape) != (n,)]
    if misshaped or (strict and (missing or unexpected)):
        raise ReferenceStateDictError(missing, unexpected, misshaped)
    converted = {}
    for key, (ours, _) in parameters.items():
        if key not in sd:
            continue
        value = torch.as_tensor(sd[key])
        if ours.endswith("tap_weight"):
            value = tap_weight_from_reference(value)
        elif value.dim() > 2:
            value = pointwise_weight_from_reference(value)
        converted[ours] = value
    module.load_state_dict(converted, strict=strict)


def reference_widths(sd: Mapping[str, Tensor], prefix: str) -> list[int]:
    """Output widths of the reference stack ``prefix`` (e.g. ``blur_conv``) in a state dict, layer by layer."""
    widths = []
    while True:
        i = len(widths)
        key = next((k for k in (f"{prefix}.{i}.composed_module.0.weight", f"{prefix}.{i}.weight") if k in sd), None)
        if key is None:
            return widths
        widths.append(int(sd[key].shape[0]))
