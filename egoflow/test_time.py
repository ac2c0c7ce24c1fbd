"""Test-time self-supervision (`egoflow test --adapt STEPS`, `egoflow predict --adapt STEPS`).

A copy of the network is fine-tuned on the pair being evaluated with the self-supervised terms only
(``self`` mode: L_nn + L_fb, docs/DESIGN.md "Training modes"), then predicts that pair. The functions here
take the two clouds and nothing else, so no ground truth can reach the adaptation. Every pair starts from
the caller's weights (per-pair adaptation): a pair's prediction does not depend on which pairs came
before it, and the caller's network is never changed.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Callable, Iterator, Optional

import torch
from torch import Tensor

from egoflow import losses
from egoflow.precision import autocast

# Chosen on synthetic FlyingThings3D-like pairs (docs/guide/evaluation.md, "Test-time self-supervision").
DEFAULT_LR = 3e-4
RESET = "pair"  # weights return to the caller's for every pair


@dataclass(frozen=True)
class AdaptationSettings:
    steps: int                      # Adam steps on the pair
    lr: float = DEFAULT_LR
    iters: Optional[int] = None     # refinement steps K while adapting and predicting (None: the model's)

    def as_dict(self) -> dict:
        return {"steps": self.steps, "lr": self.lr, "reset": RESET, "loss": "self (L_nn + L_fb)"}


def self_supervised_loss(network: torch.nn.Module, pc1: Tensor, pc2: Tensor,
                         iters: Optional[int] = None) -> tuple[Tensor, dict[str, Tensor]]:
    """The ``self`` mode's weighted total of L_nn and L_fb for (pc1, pc2) as ``network`` predicts them."""
    weights = losses.MODE_WEIGHTS["self"]
    out = network(pc1, pc2, iters=iters, keep_source=True)
    terms = losses.self_supervised_terms(
        pc1, pc2, out.flow, lambda anchor: network(anchor, pc1, iters=iters, target=out.source).flow)
    total = weights.nearest_neighbour * terms["nearest_neighbour"] + \
        weights.forward_backward * terms["forward_backward"]
    return total, terms


def adaptation_steps(network: torch.nn.Module, pc1: Tensor, pc2: Tensor, lr: float = DEFAULT_LR,
                     iters: Optional[int] = None) -> Iterator[tuple[torch.nn.Module, float]]:
    """A copy of ``network`` after each Adam step on the pair's self-supervised loss, with the loss before
    that step. Runs with gradients on whatever the caller's grad mode (the test harness predicts under
    ``torch.no_grad()``). The copy stays in eval mode, as the network predicts: no dropout, so a pair
    adapts the same way every time."""
    adapted = copy.deepcopy(network).eval()
    for parameter in adapted.parameters():
        parameter.requires_grad_(True)
    optimizer = torch.optim.Adam(adapted.parameters(), lr=lr)
    while True:
        with torch.enable_grad():
            optimizer.zero_grad(set_to_none=True)
            total, _ = self_supervised_loss(adapted, pc1, pc2, iters)
            total.backward()
            optimizer.step()
        yield adapted, float(total.detach())


def adapt(network: torch.nn.Module, pc1: Tensor, pc2: Tensor, settings: AdaptationSettings) -> torch.nn.Module:
    """A copy of ``network`` fine-tuned for ``settings.steps`` steps on (pc1, pc2); ``network`` is unchanged."""
    adapted = copy.deepcopy(network).eval()
    for (adapted, _), _ in zip(adaptation_steps(network, pc1, pc2, settings.lr, settings.iters),
                               range(settings.steps)):
        pass
    return adapted


def adapted_predictor(network: torch.nn.Module, settings: AdaptationSettings, decomposed: bool = True,
                      precision: str = "32-true") -> Callable[[Tensor, Tensor], tuple]:
    """A harness predictor (egoflow.evaluation.harness): for every pair, a fresh copy of ``network`` adapted on
    that pair, then its prediction (flow, pose, refinement steps), or (flow, None) for a total-flow model.
    The adaptation runs in float32; the prediction at ``precision`` (egoflow.precision)."""
    def predict(pc1: Tensor, pc2: Tensor):
        adapted = adapt(network, pc1, pc2, settings)
        with torch.no_grad(), autocast(precision, pc1.device.type):
            out = adapted(pc1, pc2, iters=settings.iters)
        if not decomposed:
            return out.flow, None
        return out.flow, out.pose, out.iteration_poses
    return predict
