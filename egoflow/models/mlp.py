"""Per-point layers (the reference's 1x1 Conv1d stacks), channels-last as ``nn.Linear``."""

from __future__ import annotations

from typing import Sequence

import torch.nn.functional as F
from torch import Tensor, nn

LEAKY_SLOPE = 0.1


class LeakyLinear(nn.Linear):
    """``nn.Linear`` followed by LeakyReLU(0.1) (one module, so a hook sees the activated output)."""

    def forward(self, x: Tensor) -> Tensor:
        return F.leaky_relu(super().forward(x), LEAKY_SLOPE)


class PointMLP(nn.Module):
    """Linear layers, each followed by LeakyReLU(0.1): ``(P, C_in) -> (P, widths[-1])``."""

    def __init__(self, in_channels: int, widths: Sequence[int]):
        super().__init__()
        self.layers = nn.ModuleList(LeakyLinear(a, b) for a, b in zip((in_channels, *widths[:-1]), widths))

    @property
    def out_channels(self) -> int:
        return self.layers[-1].out_features

    def forward(self, x: Tensor) -> Tensor:
        for layer in self.layers:
            x = layer(x)
        return x
