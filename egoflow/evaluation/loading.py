"""What an evaluation loads: the network of a checkpoint (no LightningModule, no training code) and the
evaluated pairs, sampled as the protocol samples them."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence

from egoflow.data_prep.errors import DataFormatError
from egoflow.checkpoint_io import CheckpointError, check_weights_fit, load_checkpoint
from egoflow.data.dataset import PairDataset, evaluation_sampling
from egoflow.models.config import load_model_config
from egoflow.models.egoflow_net import EgoFlowNet

# the attribute that holds the network in a training checkpoint's LightningModule (EgoFlowModule.model)
MODULE_PREFIX = "model."


@dataclass
class LoadedNetwork:
    """A checkpoint's network in eval mode, with the model config it was built from."""

    network: EgoFlowNet
    model: dict[str, Any]                     # the validated model config (name, variant, iters_eval, widths)
    stored: Optional[dict] = None             # a training checkpoint's whole stored run config, as stored

    @property
    def decomposed(self) -> bool:
        return self.network.pose_net is not None

    @property
    def iters_eval(self) -> int:
        return int(self.model["iters_eval"])


def load_network(path: str | os.PathLike, map_location: str = "cpu", trust: bool = False) -> LoadedNetwork:
    """The network of a training checkpoint (``egoflow fit``, ``pretrained:NAME``) or of an
    ``egoflow import-checkpoint`` file, built from the model config stored in it and on ``map_location``.
    The file is read once (:func:`egoflow.checkpoint_io.load_checkpoint`, ``trust`` as there)."""
    return network_of(load_checkpoint(path, map_location="cpu", trust=trust), path, map_location)


def network_of(payload: dict, path: str | os.PathLike, map_location: str = "cpu") -> LoadedNetwork:
    """:func:`load_network` of an already read checkpoint ``payload`` of ``path``."""
    if "hyper_parameters" not in payload and "egoflow_config" in payload:
        from egoflow.published_import import imported_network

        network = imported_network(payload, path)
        return LoadedNetwork(network.eval().to(map_location), network.config.to_dict())
    stored = (payload.get("hyper_parameters") or {}).get("config")
    if not isinstance(stored, dict):
        raise CheckpointError(f"{path}: not an egoflow training checkpoint (no config in hyper_parameters)")
    if not isinstance(stored.get("model"), dict):
        raise CheckpointError(f"{path}: not an egoflow training checkpoint (no model table in its stored config)")
    config = load_model_config(stored["model"], where=f"{path}: stored config", root="model")
    if not isinstance(payload.get("state_dict"), dict):
        raise CheckpointError(f"{path}: not an egoflow training checkpoint (no state_dict)")
    network = EgoFlowNet(config)
    state = network_state(payload["state_dict"])
    check_weights_fit(network, state, Path(path), "the model its stored config describes")
    network.load_state_dict(state)
    return LoadedNetwork(network.eval().to(map_location), config.to_dict(), stored)


def network_state(module_state: dict) -> dict:
    """A training checkpoint's weights keyed as the network's own: the module's ``model.`` prefix dropped.
    A key outside the network keeps its name, so :func:`check_weights_fit` names it as unexpected."""
    return {key[len(MODULE_PREFIX):] if key.startswith(MODULE_PREFIX) else key: value
            for key, value in module_state.items()}


def eval_dataset(paths: Sequence[Path], num_points: Optional[int], max_depth: float, seed: int,
                 limit: Optional[int] = None) -> PairDataset:
    """The evaluated pairs: ``num_points`` per cloud drawn independently with ``seed`` (None: every point),
    nearer than ``max_depth`` (a checkpoint's: :func:`egoflow.data.config.evaluation_max_depth`)."""
    if limit is not None and limit < 1:
        raise DataFormatError(", ".join(map(str, paths)), f"a limit of {limit} pairs leaves nothing to evaluate")
    ds = PairDataset(paths, evaluation_sampling(num_points, max_depth, seed), train=False)
    if limit is not None:
        ds.index = ds.index[:limit]
    return ds

