"""HPLFlowNet (Gu et al., CVPR 2019): scene flow of pc1 from two clouds' permutohedral lattices.

Built from the architecture table (:class:`egoflow.models.config.FlowNetWidths`): a DownBCL per
scale for both clouds (shared weights), a CorrBCL at every scale that has one (fed the previous
scale's correlation), an UpBCL per scale back to pc1's points with skip connections, a per-point head.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from egoflow.lattice.types import LatticePyramid
from egoflow.layers.bcl import DownBCL, UpBCL
from egoflow.layers.corr import CorrBCL
from egoflow.models.mlp import PointMLP
from egoflow.models.config import LATTICE_DIM, FlowNetWidths


class HPLFlowNet(nn.Module):
    """``forward(pc1 (P1, 3), pc2 (P2, 3), pyramid) -> flow (P1, 3)``, batch concatenated as in the lattice."""

    def __init__(self, widths: FlowNetWidths):
        super().__init__()
        self.widths = widths
        scales = widths.scales
        self.point_mlp = PointMLP(LATTICE_DIM, widths.point_mlp)
        self.down = nn.ModuleList(DownBCL(widths.down_in(s), row.down) for s, row in enumerate(scales))
        self.corr = nn.ModuleDict({
            str(s): CorrBCL(row.down[-1], widths.corr_prev(s), row.corr.patch, row.corr.out)
            for s, row in enumerate(scales) if row.corr is not None})
        self.up = nn.ModuleList(UpBCL(widths.up_in(s), row.up) for s, row in enumerate(scales))
        self.head = PointMLP(scales[0].up[-1], widths.head)
        self.head_out = nn.Linear(widths.head[-1], 3)

    @property
    def num_scales(self) -> int:
        return len(self.widths.scales)

    def forward(self, pc1: Tensor, pc2: Tensor, pyramid: LatticePyramid) -> Tensor:
        if len(pyramid) < self.num_scales:
            raise ValueError(f"HPLFlowNet needs {self.num_scales} lattice scales, got {len(pyramid)}")
        feat1, feat2 = self.point_mlp(pc1), self.point_mlp(pc2)
        down1: list[Tensor] = []
        corr: dict[int, Tensor] = {}
        previous_corr = None
        for s, down in enumerate(self.down):
            scale = pyramid[s]
            # Points of scale s are the vertices of scale s-1, so the previous output lines up with el_minus_gr.
            feat1 = down(torch.cat([scale.pc1.el_minus_gr, feat1], dim=1), scale.pc1)
            feat2 = down(torch.cat([scale.pc2.el_minus_gr, feat2], dim=1), scale.pc2)
            down1.append(feat1)
            if str(s) in self.corr:
                previous_corr = corr[s] = self.corr[str(s)](feat1, feat2, scale, previous_corr)
            else:
                previous_corr = None
        up = None
        for s in reversed(range(self.num_scales)):
            parts = []
            if up is not None:
                parts += [pyramid[s + 1].pc1.el_minus_gr, up]
            if s in corr:
                parts.append(corr[s])
            parts.append(down1[s])
            up = self.up[s](torch.cat(parts, dim=1), pyramid[s].pc1)
        return self.head_out(self.head(up))
