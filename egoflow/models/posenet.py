"""The relative pose regressor (Tishchenko et al. 2020, §3.1): Siamese lattice branches, one
correlation, global average pooling over lattice vertices, fully connected layers -> (t, Euler sxyz).

``pooling: moments`` (an option, not the paper's) adds each channel's first moments over the vertex
positions to its mean: a global mean cannot tell where in the scene a feature is, so a roll (whose
displacements cancel out) or a sideways translation against a yaw are only told apart by position.
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
from torch import Tensor, nn

from egoflow.lattice.types import CloudLattice, LatticePyramid
from egoflow.layers.bcl import DownBCL
from egoflow.layers.corr import CorrBCL
from egoflow.models.mlp import PointMLP
from egoflow.models.config import LATTICE_DIM, POSE_OUTPUTS, PoseNetWidths
from egoflow.precision import full_precision


def vertex_mean(features: Tensor, vertex_batch: Tensor, batch_size: int) -> Tensor:
    """Mean of ``(H, C)`` vertex features per sample -> ``(B, C)`` (batch concatenated, any sizes), summed in
    float32 at least (a half-type sum over thousands of vertices would keep 8 bits of it)."""
    features = full_precision(features)
    sums = features.new_zeros((batch_size, features.shape[1])).index_add(0, vertex_batch, features)
    counts = torch.bincount(vertex_batch, minlength=batch_size).clamp_min(1).to(features.dtype)
    return sums / counts[:, None]


def vertex_moments(features: Tensor, cloud: CloudLattice, batch_size: int) -> Tensor:
    """Mean of ``(H, C)`` vertex features and of their products with the vertex positions -> ``(B, C·(1+d))``.

    Positions are the lattice keys' first d coordinates (a linear image of the 3D positions), centred on
    each sample's mean and divided by its RMS distance, so the moments do not depend on the scene's scale.
    """
    features = full_precision(features)  # the positions and their products: never in a half type
    batch = cloud.vertex_batch
    d = cloud.keys.shape[1] - 1
    position = cloud.keys[:, :d].to(features.dtype)
    centred = position - vertex_mean(position, batch, batch_size)[batch]
    spread = vertex_mean(centred.square().sum(1, keepdim=True), batch, batch_size).sqrt().clamp_min(1e-6)
    unit = centred / spread[batch]
    moments = (features.unsqueeze(2) * unit.unsqueeze(1)).flatten(1)  # (H, C·d), channel-major
    return torch.cat([vertex_mean(features, batch, batch_size), vertex_mean(moments, batch, batch_size)], 1)


class PoseNet(nn.Module):
    """``forward(pc1 (P1, 3), pc2 (P2, 3), pyramid) -> (translation (B, 3), euler (B, 3), pooled (B, C))``."""

    def __init__(self, widths: PoseNetWidths):
        super().__init__()
        self.widths = widths
        last = widths.scales[-1]
        self.point_mlp = PointMLP(LATTICE_DIM, widths.point_mlp)
        self.down = nn.ModuleList(DownBCL(widths.down_in(s), row.down) for s, row in enumerate(widths.scales))
        self.corr = nn.ModuleDict({str(len(widths.scales) - 1): CorrBCL(last.down[-1], 0, last.corr.patch,
                                                                         last.corr.out)})
        self.fc = nn.ModuleList(nn.Linear(a, b) for a, b in zip((widths.pooled, *widths.fc[:-1]), widths.fc))
        self.dropout = nn.Dropout(widths.dropout)
        self.fc_out = nn.Linear(widths.fc[-1], POSE_OUTPUTS)

    @property
    def num_scales(self) -> int:
        return len(self.widths.scales)

    def encode(self, points: Tensor, clouds: Sequence[CloudLattice]) -> Tensor:
        """One Siamese branch: ``(P, 3)`` points and their clouds at the pose scales -> last-scale vertex features."""
        features = self.point_mlp(points)
        for down, cloud in zip(self.down, clouds):
            features = down(torch.cat([cloud.el_minus_gr, features], dim=1), cloud)
        return features

    def forward(self, pc1: Tensor, pc2: Tensor, pyramid: LatticePyramid, *, feat1: Optional[Tensor] = None,
                feat2: Optional[Tensor] = None) -> tuple[Tensor, Tensor, Tensor]:
        """``feat1`` / ``feat2``: a branch's output (:meth:`encode`) if already computed on this pyramid's
        pc1 / pc2 tables."""
        if len(pyramid) < self.num_scales:
            raise ValueError(f"PoseNet needs {self.num_scales} lattice scales, got {len(pyramid)}")
        scales = pyramid.scales[:self.num_scales]
        if feat1 is None:
            feat1 = self.encode(pc1, [s.pc1 for s in scales])
        if feat2 is None:
            feat2 = self.encode(pc2, [s.pc2 for s in scales])
        last = scales[-1]
        corr = self.corr[str(self.num_scales - 1)](feat1, feat2, last)
        batch = pyramid.batch_size
        if self.widths.pooling == "moments":
            pool = vertex_moments
        else:
            def pool(features: Tensor, cloud: CloudLattice, batch_size: int) -> Tensor:
                return vertex_mean(features, cloud.vertex_batch, batch_size)
        pooled = torch.cat([pool(feat1, last.pc1, batch), pool(feat2, last.pc2, batch), pool(corr, last.pc1, batch)],
                           dim=1)
        x = pooled
        for layer in self.fc:
            x = self.dropout(torch.relu(layer(x)))
        out = self.fc_out(x)
        return out[:, :3], out[:, 3:], pooled
