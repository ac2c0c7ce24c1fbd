"""CorrBCL: the bilateral correlation layer between two clouds' lattices (the reference's corr1..corr5)."""

from __future__ import annotations

from typing import Mapping, Optional, Sequence

import torch
from torch import Tensor, nn

from egoflow.lattice.types import LatticeScale
from egoflow.layers.bcl import TapStack
from egoflow.layers.fast import kernels as fast
from egoflow.layers.lattice_ops import choose, splat
from egoflow.layers.lattice_ops_naive import gather_rows
from egoflow.layers.published_weights import load_reference


class CorrBCL(nn.Module):
    """Correlate pc1 vertex neighbourhoods with displaced pc2 neighbourhoods, then filter over displacements.

    For pc1 vertex h, displacement tap i and patch tap j the reference convolves the channel
    concatenation [T1(h + o_j), T2(h + o_j + o_i)] over j (T1 = [splatted previous correlation,
    feat1], T2 = feat2), then 1x1 layers, all with LeakyReLU; then a convolution over i, 1x1
    layers, no activation on the last. The T1 half does not depend on i, so we contract it once per
    vertex instead of once per displacement (15x fewer multiplies for that half, same values).
    """

    def __init__(self, feat_channels: int, prev_channels: int, corr_widths: Sequence[int],
                 out_widths: Sequence[int], *, patch_taps: int = 15, displacement_taps: int = 15,
                 leaky_slope: float = 0.1, chunk_size: Optional[int] = None):
        super().__init__()
        self.feat_channels = feat_channels
        self.prev_channels = prev_channels
        self.chunk_size = chunk_size
        self.patch = TapStack(prev_channels + 2 * feat_channels, corr_widths, taps=patch_taps,
                              leaky_slope=leaky_slope, activate_last=True, reference_ndim=5)
        self.displacement = TapStack(corr_widths[-1], out_widths, taps=displacement_taps, leaky_slope=leaky_slope)

    def patch_correlation(self, table1: Tensor, feat2: Tensor, pc1_index: Tensor, pc2_index: Tensor) -> Tensor:
        """Patch stage for some pc1 vertices (the naive kernel of the correlation): ``(n, T_patch)``, ``(n, T_disp, T_patch)`` -> ``(n, T_disp, corr_widths[-1])``."""
        stack = self.patch
        patch_taps, _, width = stack.tap_weight.shape
        n, displacement_taps = pc2_index.shape[:2]
        own = table1.shape[1]
        first = gather_rows(table1, pc1_index).reshape(n, patch_taps * own)
        second = gather_rows(feat2, pc2_index.reshape(n, -1)).reshape(n * displacement_taps, -1)
        weight_first = stack.tap_weight[:, :own].reshape(patch_taps * own, width)
        weight_second = stack.tap_weight[:, own:].reshape(-1, width)
        per_vertex = torch.addmm(stack.tap_bias, first, weight_first)
        y = (second @ weight_second).reshape(n, displacement_taps, width) + per_vertex[:, None]
        return stack.finish(y)

    def forward(self, feat1: Tensor, feat2: Tensor, scale: LatticeScale, prev: Optional[Tensor] = None) -> Tensor:
        """``feat1 (H1, C)``, ``feat2 (H2, C)``, ``prev (P1, C')`` on the scale's pc1 points -> ``(H1, out)``."""
        if scale.corr_pc1 is None or scale.correlation_taps is None:
            raise ValueError("CorrBCL: this lattice scale has no correlation tables")
        if (prev is None) != (self.prev_channels == 0):
            raise ValueError(f"CorrBCL: built for {self.prev_channels} previous-correlation channels, "
                             f"got {'none' if prev is None else tuple(prev.shape)}")
        expected = (self.displacement.tap_weight.shape[0], self.patch.tap_weight.shape[0])
        if scale.correlation_taps != expected:
            raise ValueError(f"CorrBCL: the correlation tables have {scale.correlation_taps} (displacement, patch) "
                             f"taps, the layer {expected}")
        table1 = feat1
        if prev is not None:
            splatted = splat(prev, scale.pc1.barycentric, scale.pc1.offsets, feat1.shape[0])
            table1 = torch.cat([splatted, feat1], dim=1)
        if choose("auto", "correlation", chunked=self.chunk_size is not None) == "fast":
            patch = self.patch
            y = fast.correlation_patch(table1, feat2, scale.corr_pc1, *scale.correlation_patches(),
                                       patch.tap_weight, patch.tap_bias)
            return self.displacement.forward_gathered(patch.finish(y))
        pc1_parts, pc2_parts = [scale.corr_pc1], [scale.corr_pc2]
        if self.chunk_size is not None:
            pc1_parts, pc2_parts = scale.corr_pc1.split(self.chunk_size), scale.corr_pc2.split(self.chunk_size)
        outs = [self.displacement.forward_gathered(self.patch_correlation(table1, feat2, a, b))
                for a, b in zip(pc1_parts, pc2_parts)]
        return outs[0] if len(outs) == 1 else torch.cat(outs, dim=0)

    def load_reference_state_dict(self, sd: Mapping[str, Tensor], *, strict: bool = True) -> None:
        """Load a reference BilateralCorrelationFlex state dict, e.g. ``corr1.*`` with the prefix removed."""
        parameters = self.patch.reference_parameters("corr_conv", "patch")
        parameters |= self.displacement.reference_parameters("blur_conv", "displacement")
        buffers = {"feat_indices": self.feat_channels, "out_indices": self.displacement.out_channels}
        if self.prev_channels:
            buffers["feat1_indices"] = self.prev_channels + self.feat_channels
        load_reference(self, sd, parameters, buffers, strict=strict)
