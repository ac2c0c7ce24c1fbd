"""The networks: HPLFlowNet (non-rigid flow), PoseNet (ego-motion), EgoFlowNet (both, K-step refinement)."""

from egoflow.models.egoflow_net import EgoFlowNet, EgoFlowOutput, lattice_scales
from egoflow.models.hplflownet import HPLFlowNet
from egoflow.models.posenet import PoseNet
from egoflow.models.config import ModelConfig, load_model_config


def build_model(name_or_path="paper", **overrides) -> EgoFlowNet:
    """An EgoFlowNet from a model preset name, YAML path or dict (see :func:`egoflow.models.config.load_model_config`)."""
    return EgoFlowNet(load_model_config(name_or_path, **overrides))


__all__ = ["EgoFlowNet", "EgoFlowOutput", "HPLFlowNet", "ModelConfig", "PoseNet", "build_model", "lattice_scales"]
