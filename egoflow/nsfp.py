"""Neural Scene Flow Prior (Li, Kaesemodel Pontes, Lucey, NeurIPS 2021): a per-pair optimised MLP as a baseline.

For each pair an MLP ``f`` from a point of pc1 to its flow is fitted from scratch on the truncated Chamfer
distance between ``pc1 + f(pc1)`` and pc2, plus a cycle term: a second MLP ``g`` maps the moved points back,
and ``pc1 + f(pc1) - g(pc1 + f(pc1))`` is pulled onto pc1 by the same distance. Adam with early stopping on
the loss; the flow returned is the one of the lowest loss seen. No label is read.

:data:`PAPER` holds the authors' settings for FlyingThings3D (their released command); :data:`FAST` is a bounded
variant (the paper's 2048 fitting points, at most 20 s of CPU time per pair). docs/guide/evaluation.md
sets both against the paper.

Nearest neighbours come from small_gicp's exact KD-tree (built on the detached points each step, a few ms at
8192 points, against seconds for a dense 8192 × 8192 distance matrix on a CPU); the squared distances of the
chosen pairs are recomputed in torch, so the gradient flows through them.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, replace
from typing import Callable, Optional

import numpy as np
import small_gicp
import torch
from torch import Tensor, nn

_ACTIVATIONS = {"relu": nn.ReLU, "sigmoid": nn.Sigmoid}


@dataclass(frozen=True)
class NSFPSettings:
    hidden_layers: int = 8            # Linear + activation layers of width `width`, then a linear 3-vector head
    width: int = 128
    activation: str = "relu"
    lr: float = 0.008                 # Adam
    weight_decay: float = 1e-4        # Adam's L2 term, on both networks
    max_iterations: int = 5000        # loss evaluations at most
    patience: int = 30                # stop after this many evaluations without an improvement of min_delta
    min_delta: float = 1e-4
    truncation: float = 2.0           # squared NN distances (m²) at or above this count 0 in the Chamfer mean
    backward: bool = True             # the cycle term with its backward network
    fit_points: Optional[int] = None  # fit on this many points drawn from each cloud (None: all); flow at all
    max_seconds: Optional[float] = None  # cap on the fit's CPU time, all threads (None: none)
    seed: int = 0                     # initial weights (and the fitting-point draw)
    num_threads: int = 1              # KD-tree build and search

    def __post_init__(self) -> None:
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, not {self.activation!r}")
        if self.hidden_layers < 1 or self.width < 1 or self.max_iterations < 1 or self.patience < 1:
            raise ValueError("hidden_layers, width, max_iterations and patience must be >= 1")
        if self.fit_points is not None and self.fit_points < 1:
            raise ValueError("fit_points must be >= 1 or None")


PAPER = NSFPSettings()
FAST = NSFPSettings(fit_points=2048, max_seconds=20.0)


@dataclass
class NSFPFit:
    flow: Tensor        # (N, 3) at every point of pc1
    iterations: int     # loss evaluations made
    stopped: str        # "early stopping", "max iterations", "time cap" or "non-finite loss"
    best_loss: float


class NearestNeighbours:
    """Exact nearest neighbour in a fixed cloud (small_gicp KD-tree, float64)."""

    def __init__(self, points: Tensor, num_threads: int = 1):
        self._num_threads = num_threads
        self._tree = small_gicp.KdTree(_as_array(points), num_threads)

    def __call__(self, queries: Tensor) -> Tensor:
        """Index into the cloud of each query's nearest point, (Q,) int64 on the queries' device."""
        indices, _ = self._tree.batch_nearest_neighbor_search(_as_array(queries), self._num_threads)
        return torch.from_numpy(np.asarray(indices, dtype=np.int64).reshape(-1)).to(queries.device)


def _as_array(points: Tensor) -> np.ndarray:
    return np.ascontiguousarray(points.detach().cpu().double().numpy())


def truncated_chamfer(x: Tensor, y: Tensor, x_index: Optional[NearestNeighbours] = None,
                      y_index: Optional[NearestNeighbours] = None, truncation: float = 2.0,
                      num_threads: int = 1) -> Tensor:
    """Mean squared NN distance x→y plus y→x; pairs at or above ``truncation`` (m²) count 0 in the mean.

    ``x_index`` / ``y_index``: prebuilt searches of a cloud that does not change between calls."""
    x_index = x_index or NearestNeighbours(x, num_threads)
    y_index = y_index or NearestNeighbours(y, num_threads)
    total = x.new_zeros(())
    for a, b, index in ((x, y, y_index), (y, x, x_index)):
        squared = (a - b[index(a)]).square().sum(-1)
        total = total + torch.where(squared < truncation, squared, torch.zeros_like(squared)).mean()
    return total


def flow_network(settings: NSFPSettings) -> nn.Sequential:
    layers: list[nn.Module] = []
    width_in = 3
    for _ in range(settings.hidden_layers):
        layers += [nn.Linear(width_in, settings.width), _ACTIVATIONS[settings.activation]()]
        width_in = settings.width
    layers.append(nn.Linear(width_in, 3))
    return nn.Sequential(*layers)


class _EarlyStopping:
    """True once ``patience`` losses in a row failed to beat the best by more than ``min_delta``."""

    def __init__(self, patience: int, min_delta: float):
        self.patience, self.min_delta = patience, min_delta
        self.best, self.bad = math.inf, 0

    def step(self, loss: float) -> bool:
        if loss < self.best - self.min_delta:
            self.best, self.bad = loss, 0
        else:
            self.bad += 1
        return self.bad >= self.patience


def _draw(points: Tensor, count: Optional[int], generator: torch.Generator) -> Tensor:
    if count is None or count >= len(points):
        return points
    return points[torch.randperm(len(points), generator=generator)[:count].to(points.device)]


def nsfp_fit(pc1: Tensor, pc2: Tensor, settings: NSFPSettings = PAPER,
             clock: Callable[[], float] = time.process_time) -> NSFPFit:
    """Fit NSFP to one pair, ``pc1`` (N, 3) and ``pc2`` (M, 3); ``clock`` times ``max_seconds``.

    The cap counts this process's CPU time, not the wall clock: on an idle CPU it bounds the wall time
    too (more so with several threads), and on a shared one the fit is not cut short by other programs."""
    start = clock()
    dtype = pc1.dtype if pc1.is_floating_point() else torch.float32
    with torch.random.fork_rng(devices=[]), torch.enable_grad():  # seeded without moving the caller's RNG
        torch.manual_seed(settings.seed)
        draw = torch.Generator().manual_seed(settings.seed)
        x1 = _draw(pc1.detach().to(dtype), settings.fit_points, draw)
        x2 = _draw(pc2.detach().to(dtype), settings.fit_points, draw)
        forward = flow_network(settings).to(device=pc1.device, dtype=dtype)
        nets = [forward]
        if settings.backward:
            nets.append(copy.deepcopy(forward))  # the authors start both networks from the same weights
        optimizer = torch.optim.Adam([p for net in nets for p in net.parameters()], lr=settings.lr,
                                     weight_decay=settings.weight_decay)
        x1_index = NearestNeighbours(x1, settings.num_threads)
        x2_index = NearestNeighbours(x2, settings.num_threads)
        stopping = _EarlyStopping(settings.patience, settings.min_delta)
        best_loss, best_state, stopped = math.inf, copy.deepcopy(forward.state_dict()), "max iterations"
        iterations = 0
        for iterations in range(1, settings.max_iterations + 1):
            moved = x1 + forward(x1)
            loss = truncated_chamfer(moved, x2, y_index=x2_index, truncation=settings.truncation,
                                     num_threads=settings.num_threads)
            if settings.backward:
                returned = moved - nets[1](moved)
                loss = loss + truncated_chamfer(returned, x1, y_index=x1_index, truncation=settings.truncation,
                                                num_threads=settings.num_threads)
            value = loss.item()
            if not math.isfinite(value):
                stopped = "non-finite loss"
                break
            if value <= best_loss:
                best_loss, best_state = value, copy.deepcopy(forward.state_dict())
            if stopping.step(value):
                stopped = "early stopping"
                break
            if settings.max_seconds is not None and clock() - start >= settings.max_seconds:
                stopped = "time cap"
                break
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        forward.load_state_dict(best_state)
        with torch.no_grad():
            flow = forward(pc1.detach().to(dtype)).to(pc1.dtype)
    return NSFPFit(flow=flow, iterations=iterations, stopped=stopped, best_loss=best_loss)


def nsfp_flow(pc1: Tensor, pc2: Tensor, settings: NSFPSettings = PAPER) -> Tensor:
    """NSFP flow of ``pc1`` towards ``pc2``: (N, 3) or batched (B, N, 3), each sample fitted on its own."""
    if pc1.dim() == 2:
        return nsfp_fit(pc1, pc2, settings).flow
    return torch.stack([nsfp_fit(a, b, settings).flow for a, b in zip(pc1, pc2)])


def settings_for(name: str, seed: int = 0) -> NSFPSettings:
    """The settings of ``--baseline nsfp`` or ``nsfp-fast`` with the run's seed."""
    return replace({"nsfp": PAPER, "nsfp-fast": FAST}[name], seed=seed)
