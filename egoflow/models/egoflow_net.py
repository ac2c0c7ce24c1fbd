"""The decomposed scene-flow model (Tishchenko et al. 2020, §3.1): ego-motion refined K times, plus
non-rigid residual flow from HPLFlowNet on the pose-compensated cloud.

``T_0 = I``; at iteration i the pose network sees ``(T_i · pc1, pc2)`` and its lattice, predicts
``ΔT_i``, ``T_{i+1} = ΔT_i · T_i`` and the lattice is rebuilt on the moved cloud (only the scales the
pose network needs, except after the last iteration, when HPLFlowNet needs them all). Total flow =
``d_nr + (T · pc1 - pc1)``, i.e. ``d_nr + (R - I) pc1 + t``. Gradients reach the pose network through
the composition and through the moved coordinates that the point MLPs read; the lattice of the moved
cloud is a constant, as in the authors' code. ``lattice_gradient`` keeps the graph of the positions in
scale 0's ``el_minus_gr`` too (an extra path, docs/DESIGN.md "Deliberate differences").
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Optional, Sequence, Union

import torch
from torch import Tensor, nn

from egoflow import geometry
from egoflow.lattice.build import build_lattice, CloudPyramid, build_cloud_lattice, join_lattices, lattice_dtype
from egoflow.lattice.scales import ScaleSpec, ScaleTable
from egoflow.lattice.types import LatticePyramid
from egoflow.models.hplflownet import HPLFlowNet
from egoflow.models.posenet import PoseNet
from egoflow.models.config import ModelConfig, load_model_config
from egoflow.precision import float32_region, full_precision

Clouds = Union[Tensor, Sequence[Tensor]]  # (B, N, 3), or B clouds (N_b, 3) of any sizes


@dataclass
class EncodedCloud:
    """A cloud as the model prepared it: its lattice at every scale and (decomposed variant) the pose
    network's branch output on it. The self-supervised cycle's second pass targets the first pass's pc1,
    which never moved: it takes these instead of computing them again (``forward(target=...)``)."""

    lattice: CloudPyramid
    features: Optional[Tensor] = None


@dataclass
class EgoFlowOutput:
    """What the model returns. Flows are (B, N, 3) for a batched tensor input, lists of (N_b, 3) for lists."""

    flow: Clouds                     # total scene flow of pc1's points
    flow_nonrigid: Clouds            # non-rigid residual (HPLFlowNet on the compensated cloud)
    pose: Tensor                     # (B, 4, 4) composed relative pose T (identity for "total")
    euler: Tensor                    # (B, 3) Euler angles (sxyz) of T's rotation
    translation: Tensor              # (B, 3) T's translation
    iteration_poses: list[Tensor] = field(default_factory=list)        # ΔT_i, (B, 4, 4) each
    iteration_euler: list[Tensor] = field(default_factory=list)        # raw regressor outputs per iteration
    iteration_translation: list[Tensor] = field(default_factory=list)
    lattice_sizes: list[list[tuple[int, int]]] = field(default_factory=list)  # per rebuild: (H1, H2) per scale
    source: Optional[EncodedCloud] = None  # pc1 unmoved, with ``keep_source=True``


def lattice_scales(cfg: ModelConfig) -> ScaleTable:
    """The lattice scale table of a model config: its factors, radius-1 blur, radius-1 correlations where
    HPLFlowNet or the pose network (at its last scale) correlates."""
    pose_corr = len(cfg.pose.scales) - 1 if cfg.pose is not None and cfg.variant == "decomposed" else -1
    return ScaleTable(tuple(ScaleSpec(r.factor, 1, *((1, 1) if r.corr is not None or s == pose_corr else (-1, -1)))
                            for s, r in enumerate(cfg.flow.scales)))


def _flat(clouds: Clouds) -> Tensor:
    return clouds.reshape(-1, clouds.shape[-1]) if isinstance(clouds, Tensor) else torch.cat(list(clouds))


def _unflat(flat: Tensor, like: Clouds) -> Clouds:
    if isinstance(like, Tensor):
        return flat.reshape(like.shape)
    return list(flat.split([c.shape[0] for c in like]))


def _move(pose: Tensor, clouds: Clouds) -> Clouds:
    if isinstance(clouds, Tensor):
        return geometry.apply_pose(pose, clouds)
    return [geometry.apply_pose(pose[b], c) for b, c in enumerate(clouds)]


def _detach(clouds: Clouds) -> Clouds:
    return clouds.detach() if isinstance(clouds, Tensor) else [c.detach() for c in clouds]


def _batch_size(clouds: Clouds) -> int:
    return clouds.shape[0] if isinstance(clouds, Tensor) else len(clouds)


def _check_clouds(pc1: Clouds, pc2: Clouds) -> None:
    for name, clouds in (("pc1", pc1), ("pc2", pc2)):
        items = [clouds] if isinstance(clouds, Tensor) else list(clouds)
        for c in items:
            if c.shape[-1] != 3 or c.dim() != (3 if isinstance(clouds, Tensor) else 2):
                raise ValueError(f"{name}: expected (B, N, 3) or a list of (N, 3) clouds, got {tuple(c.shape)}")
    if _batch_size(pc1) != _batch_size(pc2):
        raise ValueError(f"pc1 has {_batch_size(pc1)} clouds, pc2 {_batch_size(pc2)}")


class EgoFlowNet(nn.Module):
    """``model(pc1, pc2) -> EgoFlowOutput``; variant ``total`` (HPLFlowNet alone) or ``decomposed``."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.config = cfg
        self.flow_net = HPLFlowNet(cfg.flow)
        self.pose_net = PoseNet(cfg.pose) if cfg.variant == "decomposed" else None
        self.scales = lattice_scales(cfg)

    def parameter_counts(self) -> dict[str, int]:
        """Learnable parameters per part: HPLFlowNet's point MLP, DownBCLs, CorrBCLs, UpBCLs, head; PoseNet."""
        counts = {f"flow_net.{name}": sum(p.numel() for p in part.parameters())
                  for name, part in self.flow_net.named_children()}
        counts["flow_net"] = sum(p.numel() for p in self.flow_net.parameters())
        if self.pose_net is not None:
            counts["pose_net"] = sum(p.numel() for p in self.pose_net.parameters())
        counts["total"] = sum(p.numel() for p in self.parameters())
        return counts

    @property
    def iterations(self) -> int:
        """K in the current mode (``iters_train`` while training, ``iters_eval`` otherwise)."""
        return self.config.iters_train if self.training else self.config.iters_eval

    def build_lattice(self, pc1: Clouds, pc2: Clouds, num_scales: Optional[int] = None, *,
                      position_gradient: bool = False) -> LatticePyramid:
        return build_lattice(pc1, pc2, self.scales, mode=self.config.lattice_mode, num_scales=num_scales,
                             position_gradient=position_gradient, tables=self.config.lattice_tables)

    def build_cloud(self, cloud: Clouds, num_scales: Optional[int] = None, *, position_gradient: bool = False,
                    dtype: Optional[torch.dtype] = None) -> CloudPyramid:
        """One cloud's lattice at this model's scales, to join with the other's (``egoflow.lattice.build``)."""
        return build_cloud_lattice(cloud, self.scales, mode=self.config.lattice_mode, num_scales=num_scales,
                                   position_gradient=position_gradient, dtype=dtype, tables=self.config.lattice_tables)

    def forward(self, pc1: Clouds, pc2: Clouds, *, iters: Optional[int] = None,
                pyramid: Optional[LatticePyramid] = None, detach_between_steps: bool = False,
                lattice_gradient: bool = False, target: Optional[EncodedCloud] = None,
                keep_source: bool = False) -> EgoFlowOutput:
        """``pyramid``: the lattice of the unmoved (pc1, pc2), if already built (at least the pose scales).

        ``detach_between_steps``: each step (and the final HPLFlowNet) sees the moved cloud as a constant, as
        iterative registration networks commonly train; the composed pose, and so the ego-motion part of the
        flow, still carries every step's gradient. ``lattice_gradient``: every lattice's scale-0
        ``el_minus_gr`` keeps the graph of the positions (``build_lattice(position_gradient=True)``).
        ``target``: pc2 as this model encoded it before, in a call with the same options (``source`` of
        that call's output, which ``keep_source`` fills); it is used instead of building it again."""
        _check_clouds(pc1, pc2)
        batch = _batch_size(pc1)
        flat2 = _flat(pc2)
        first = _flat(pc1)
        k = self.iterations if iters is None else iters
        dtype = lattice_dtype(first.dtype)
        cloud = functools.partial(self.build_cloud, position_gradient=lattice_gradient, dtype=dtype)
        if self.pose_net is None or k == 0:
            source = None
            if pyramid is None or len(pyramid) < len(self.scales):
                lattice1 = cloud(pc1)
                pyramid = join_lattices(lattice1, target.lattice if target is not None else cloud(pc2))
                source = EncodedCloud(lattice1) if keep_source else None
            elif keep_source:
                raise ValueError("keep_source needs the model to build pc1's lattice (no pyramid=)")
            flow = full_precision(self.flow_net(first, flat2, pyramid))
            eye = geometry.identity_pose(batch, dtype=first.dtype, device=first.device)
            out = _unflat(flow, pc1)
            return EgoFlowOutput(out, out, eye, torch.zeros_like(eye[:, :3, 3]), eye[:, :3, 3].clone(),
                                 lattice_sizes=[_sizes(pyramid)], source=source)

        pose_scales = self.pose_net.num_scales
        # pc2 never moves: it is hashed once, at every scale, and joined to each rebuilt lattice of pc1; its
        # branch of the Siamese pose network is computed once too.
        lattice2 = target.lattice if target is not None else cloud(pc2)
        source = None
        if pyramid is None:
            lattice1 = cloud(pc1, None if keep_source else pose_scales)
            pyramid = join_lattices(lattice1, lattice2, pose_scales)
            if keep_source:
                source = EncodedCloud(lattice1, self.pose_net.encode(first, lattice1.clouds[:pose_scales]))
        elif keep_source:
            raise ValueError("keep_source needs the model to build pc1's lattice (no pyramid=)")
        if target is not None:
            feat2 = target.features
        else:
            feat2 = self.pose_net.encode(flat2, lattice2.clouds[:pose_scales])
        pose = geometry.identity_pose(batch, dtype=first.dtype, device=first.device)
        moved = pc1
        seen = pc1  # what the networks see: ``moved``, or a constant copy of it
        steps, eulers, translations, sizes = [], [], [], []
        for i in range(k):
            feat1 = source.features if i == 0 and source is not None else None
            translation, euler, _ = self.pose_net(_flat(seen), flat2, pyramid, feat1=feat1, feat2=feat2)
            translation, euler = full_precision(translation), full_precision(euler)
            with float32_region(first.device):  # the poses and the moved cloud keep the clouds' type
                step = geometry.pose_from_euler(euler, translation)
                pose = geometry.compose(step, pose)
                moved = _move(step, moved)  # ΔT applied to the moved cloud, as the reference does
            seen = _detach(moved) if detach_between_steps else moved
            last = i == k - 1
            lattice1 = cloud(seen, None if last else pose_scales)
            pyramid = join_lattices(lattice1, lattice2)
            steps.append(step)
            eulers.append(euler)
            translations.append(translation)
            sizes.append(_sizes(pyramid))
        moved_flat = _flat(moved)
        nonrigid = full_precision(self.flow_net(_flat(seen), flat2, pyramid))
        with float32_region(first.device):
            euler_total = geometry.matrix_to_euler(geometry.rotation_of(pose))
        return EgoFlowOutput(
            flow=_unflat(nonrigid + (moved_flat - first), pc1), flow_nonrigid=_unflat(nonrigid, pc1), pose=pose,
            euler=euler_total, translation=geometry.translation_of(pose),
            iteration_poses=steps, iteration_euler=eulers, iteration_translation=translations, lattice_sizes=sizes,
            source=source)


def _sizes(pyramid: LatticePyramid) -> list[tuple[int, int]]:
    """Total vertex counts (pc1, pc2) per scale, over the batch."""
    return [(s.pc1.num_vertices, s.pc2.num_vertices) for s in pyramid.scales]


def build_model(name_or_path="paper", **overrides) -> EgoFlowNet:
    """An EgoFlowNet from a model preset name, YAML path or dict (:func:`egoflow.models.config.load_model_config`)."""
    return EgoFlowNet(load_model_config(name_or_path, **overrides))
