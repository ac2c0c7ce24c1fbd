"""Bilateral convolution layers: DownBCL (splat + blur) and UpBCL (blur + slice), and their conv stack."""

from __future__ import annotations

import math
from typing import Mapping, Optional, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egoflow.lattice.types import CloudLattice
from egoflow.layers.lattice_ops import blur, slice_features, splat
from egoflow.layers.published_weights import load_reference, reference_stack_shapes


class TapStack(nn.Module):
    """A T-tap lattice convolution followed by 1x1 layers (the reference's ``blur_conv`` / ``corr_conv``).

    LeakyReLU follows every layer except the last, and the last too when ``activate_last``.
    ``tap_weight`` is ``(T, C_in, widths[0])``: tap t's ``(C_in, C_out)`` matrix, in the lattice
    offset order of the neighbour table.
    """

    def __init__(self, in_channels: int, widths: Sequence[int], *, taps: int, leaky_slope: float = 0.1,
                 activate_last: bool = False, reference_ndim: int = 4):
        super().__init__()
        if not widths:
            raise ValueError("TapStack needs at least one width")
        self.leaky_slope = leaky_slope
        self.activate_last = activate_last
        self.reference_ndim = reference_ndim  # 4: reference Conv2d weights, 5: Conv3d (correlation)
        self.tap_weight = nn.Parameter(torch.empty(taps, in_channels, widths[0]))
        self.tap_bias = nn.Parameter(torch.empty(widths[0]))
        self.mixes = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # PyTorch's default Conv init (kaiming_uniform with a=sqrt(5)) is U(+-1/sqrt(fan_in)).
        bound = 1.0 / math.sqrt(self.tap_weight.shape[0] * self.tap_weight.shape[1])
        nn.init.uniform_(self.tap_weight, -bound, bound)
        nn.init.uniform_(self.tap_bias, -bound, bound)

    @property
    def out_channels(self) -> int:
        return self.mixes[-1].out_features if self.mixes else self.tap_weight.shape[2]

    def is_activated(self, layer: int) -> bool:
        return layer < len(self.mixes) or self.activate_last

    def finish(self, y: Tensor, *, stop_before_last: bool = False) -> Tensor:
        """Everything after the tap contraction: activations and the 1x1 layers (all but the last if asked)."""
        mixes = list(self.mixes)[:-1] if stop_before_last else self.mixes
        if self.is_activated(0):
            y = F.leaky_relu(y, self.leaky_slope)
        for i, linear in enumerate(mixes, start=1):
            y = linear(y)
            if self.is_activated(i):
                y = F.leaky_relu(y, self.leaky_slope)
        return y

    def forward(self, table: Tensor, neighbors: Tensor, *, chunk_size: Optional[int] = None) -> Tensor:
        """Lattice table ``(H_src, C_in)``, neighbour table ``(H, T)`` -> ``(H, out_channels)``."""
        return self.finish(blur(table, neighbors, self.tap_weight, self.tap_bias, chunk_size=chunk_size))

    def forward_gathered(self, gathered: Tensor) -> Tensor:
        """Already gathered taps ``(..., T, C_in)`` -> ``(..., out_channels)``, the taps in one matmul."""
        taps, channels, width = self.tap_weight.shape
        flat = gathered.reshape(-1, taps * channels)
        y = torch.addmm(self.tap_bias, flat, self.tap_weight.reshape(taps * channels, width))
        return self.finish(y.reshape(*gathered.shape[:-2], width))

    def reference_parameters(self, prefix: str, ours: str) -> dict[str, tuple[str, tuple[int, ...]]]:
        return reference_stack_shapes(self, prefix, ours)


class DownBCL(nn.Module):
    """Splat point features onto the lattice (density-normalised), then blur (the reference's bcn1..bcn7)."""

    def __init__(self, in_channels: int, widths: Sequence[int], *, taps: int = 15, leaky_slope: float = 0.1,
                 chunk_size: Optional[int] = None):
        super().__init__()
        self.in_channels = in_channels
        self.chunk_size = chunk_size
        self.blur = TapStack(in_channels, widths, taps=taps, leaky_slope=leaky_slope)

    def forward(self, features: Tensor, cloud: CloudLattice) -> Tensor:
        """``(P, C_in)`` on the cloud's points -> ``(H, widths[-1])`` on its vertices."""
        table = splat(features, cloud.barycentric, cloud.offsets, cloud.num_vertices)
        return self.blur(table, cloud.blur_neighbors, chunk_size=self.chunk_size)

    def load_reference_state_dict(self, sd: Mapping[str, Tensor], *, strict: bool = True) -> None:
        """Load a reference BilateralConvFlex (splat) state dict, e.g. ``bcn1.*`` with the prefix removed."""
        load_reference(self, sd, self.blur.reference_parameters("blur_conv", "blur"),
                       {"feat_indices": self.in_channels}, strict=strict)


class UpBCL(nn.Module):
    """Blur a lattice table, slice it at the cloud's points, add a per-channel bias (bcn1_..bcn7_)."""

    def __init__(self, in_channels: int, widths: Sequence[int], *, taps: int = 15, leaky_slope: float = 0.1,
                 chunk_size: Optional[int] = None):
        super().__init__()
        self.in_channels = in_channels
        self.chunk_size = chunk_size
        self.blur = TapStack(in_channels, widths, taps=taps, leaky_slope=leaky_slope)
        self.bias = nn.Parameter(torch.zeros(widths[-1]))  # zeros, as the reference initialises it

    def forward(self, table: Tensor, cloud: CloudLattice) -> Tensor:
        """``(H, C_in)`` on the cloud's vertices -> ``(P, widths[-1])`` on its points."""
        stack = self.blur
        blurred = blur(table, cloud.blur_neighbors, stack.tap_weight, stack.tap_bias, chunk_size=self.chunk_size)
        if stack.mixes and cloud.num_points < cloud.num_vertices:
            # Slicing is linear, so the last (activation-free) 1x1 layer commutes with it:
            # slice(Y W + b) = slice(Y) W + (sum_k w_k) b. Applying it on the fewer rows saves work
            # (bcn1_: 8192 points against 18.6k vertices).
            last = stack.mixes[-1]
            sliced = slice_features(stack.finish(blurred, stop_before_last=True), cloud.barycentric, cloud.offsets)
            out = F.linear(sliced, last.weight) + cloud.barycentric.sum(1, keepdim=True) * last.bias
        else:
            out = slice_features(stack.finish(blurred), cloud.barycentric, cloud.offsets)
        return out + self.bias

    def load_reference_state_dict(self, sd: Mapping[str, Tensor], *, strict: bool = True) -> None:
        """Load a reference BilateralConvFlex (slice) state dict, e.g. ``bcn1_.*`` with the prefix removed."""
        parameters = self.blur.reference_parameters("blur_conv", "blur")
        parameters["bias"] = ("bias", tuple(self.bias.shape))
        load_reference(self, sd, parameters,
                       {"feat_indices": self.in_channels, "out_indices": self.bias.shape[0]}, strict=strict)
