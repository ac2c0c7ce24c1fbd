"""Neural Scene Flow Prior baseline: the fit, its nearest-neighbour search, its stopping rules, `test --baseline`."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import egoflow.nsfp as nsfp
from egoflow.cli.app import app
from egoflow.nsfp import FAST, PAPER, NearestNeighbours, _EarlyStopping, nsfp_fit, nsfp_flow, settings_for, \
    truncated_chamfer

runner = CliRunner()
TINY = replace(PAPER, hidden_layers=3, width=32)  # the paper's recipe on a network small enough for the suite


def _cloud(n: int, seed: int, extent=(4.0, 2.0, 4.0)) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 3, generator=g) * torch.tensor(extent)


def _epe(flow: torch.Tensor, truth: torch.Tensor) -> float:
    return (flow - truth).norm(dim=-1).mean().item()


@pytest.mark.parametrize("translation", [(0.15, -0.05, 0.1), (-0.08, 0.12, -0.2)])
def test_nsfp_recovers_a_rigid_translation_far_better_than_zero_flow(translation):
    pc1 = _cloud(200, seed=1)
    t = torch.tensor(translation)
    pc2 = pc1 + t
    fit = nsfp_fit(pc1, pc2, replace(TINY, max_iterations=300))
    truth = t.expand_as(pc1)
    assert _epe(fit.flow, truth) < 0.2 * _epe(torch.zeros_like(pc1), truth)
    assert fit.best_loss < truncated_chamfer(pc1, pc2).item()


def _brute_nearest(queries: np.ndarray, points: np.ndarray) -> np.ndarray:
    squared = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(-1)
    return squared.argmin(1)


@pytest.mark.parametrize("n_points, n_queries, seed", [(1, 5, 0), (50, 300, 1), (700, 200, 2)])
def test_nearest_neighbours_match_a_brute_force_search(n_points, n_queries, seed):
    points, queries = _cloud(n_points, seed), _cloud(n_queries, seed + 10, extent=(5.0, 3.0, 5.0))
    found = NearestNeighbours(points)(queries).numpy()
    np.testing.assert_array_equal(found, _brute_nearest(queries.double().numpy(), points.double().numpy()))


def _dense_chamfer(x: torch.Tensor, y: torch.Tensor, truncation: float) -> torch.Tensor:
    squared = (x[:, None, :] - y[None, :, :]).square().sum(-1)
    total = x.new_zeros(())
    for nearest in (squared.min(1).values, squared.min(0).values):
        total = total + torch.where(nearest < truncation, nearest, torch.zeros_like(nearest)).mean()
    return total


@pytest.mark.parametrize("truncation, shift", [(2.0, 0.3), (0.05, 0.2), (2.0, 1.6)])
def test_truncated_chamfer_and_its_gradient_match_the_dense_computation(truncation, shift):
    x0, y = _cloud(200, 3).double(), _cloud(150, 4).double() + shift
    x_fast, x_dense = x0.clone().requires_grad_(True), x0.clone().requires_grad_(True)
    fast, dense = truncated_chamfer(x_fast, y, truncation=truncation), _dense_chamfer(x_dense, y, truncation)
    fast.backward()
    dense.backward()
    torch.testing.assert_close(fast, dense, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(x_fast.grad, x_dense.grad, rtol=1e-12, atol=1e-12)
    assert x_fast.grad.abs().sum() > 0


def test_truncation_drops_far_pairs_from_the_mean():
    x = torch.zeros(2, 3)
    y = torch.tensor([[0.1, 0.0, 0.0], [5.0, 0.0, 0.0]])
    # x→y: both x find (0.1,0,0): 0.01 each; y→x: 0.01 and 25 (dropped at 2 m²); means over all points
    assert truncated_chamfer(x, y, truncation=2.0).item() == pytest.approx(0.01 + 0.005)
    assert truncated_chamfer(x, y, truncation=30.0).item() == pytest.approx(0.01 + (0.01 + 25.0) / 2)


def test_early_stopping_counts_losses_without_a_min_delta_improvement():
    rule = _EarlyStopping(patience=3, min_delta=0.1)
    assert [rule.step(v) for v in (1.0, 0.85, 0.8, 0.78, 0.77)] == [False, False, False, False, True]
    rule = _EarlyStopping(patience=2, min_delta=0.1)
    assert not any(rule.step(v) for v in (1.0, 0.8, 0.6, 0.4, 0.2))  # improving by more than min_delta


@pytest.mark.parametrize("patience", [1, 4])
def test_a_fit_that_cannot_improve_stops_after_patience_losses(patience):
    pc1 = _cloud(100, 5)
    fit = nsfp_fit(pc1, pc1 + 0.1, replace(TINY, lr=0.0, weight_decay=0.0, patience=patience, max_iterations=1000))
    assert fit.stopped == "early stopping" and fit.iterations == patience + 1


def test_the_iteration_cap_holds():
    pc1 = _cloud(100, 6)
    fit = nsfp_fit(pc1, pc1 + 0.1, replace(TINY, max_iterations=7, patience=1000))
    assert fit.stopped == "max iterations" and fit.iterations == 7


@pytest.mark.parametrize("cap", [3.0, 5.5])
def test_the_time_cap_holds(cap):
    ticks = itertools.count()
    clock = lambda: float(next(ticks))  # noqa: E731  one second per reading: a deterministic clock
    pc1 = _cloud(100, 7)
    fit = nsfp_fit(pc1, pc1 + 0.1, replace(TINY, max_seconds=cap, patience=1000), clock=clock)
    assert fit.stopped == "time cap" and fit.iterations == math.ceil(cap)


def test_the_bounded_variant_fits_on_a_subsample_and_flows_every_point():
    assert FAST.fit_points is not None and FAST.max_seconds is not None
    assert replace(FAST, fit_points=None, max_seconds=None) == PAPER  # otherwise the paper's recipe
    pc1 = _cloud(400, 8)
    flow = nsfp_flow(pc1, pc1 + 0.1, replace(FAST, hidden_layers=3, width=32, fit_points=50, max_iterations=3))
    assert flow.shape == pc1.shape and torch.isfinite(flow).all()


def test_the_fit_is_seeded_and_leaves_the_global_generator_alone():
    pc1 = _cloud(150, 9)
    pc2 = pc1 + torch.tensor([0.1, 0.0, 0.05])
    short = replace(TINY, max_iterations=5, patience=1000)
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a = nsfp_flow(pc1[None], pc2[None], short)
    assert torch.equal(torch.random.get_rng_state(), before)
    b = nsfp_flow(pc1[None], pc2[None], short)
    c = nsfp_flow(pc1[None], pc2[None], replace(short, seed=1))
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_settings_for_names_the_paper_and_the_bounded_variant():
    assert settings_for("nsfp", seed=3) == replace(PAPER, seed=3)
    assert settings_for("nsfp-fast", seed=4) == replace(FAST, seed=4)


@pytest.mark.parametrize("name", ["nsfp", "nsfp-fast"])
def test_test_baseline_nsfp_end_to_end_on_prep_synthetic_pairs(name, tmp_path, monkeypatch):
    data = tmp_path / "data"
    result = runner.invoke(app, ["prep", "synthetic", str(data), "--scenes", "flyingthings", "--pairs", "2",
                                 "--points", "400", "--val-fraction", "0.5", "--seed", "1"])
    assert result.exit_code == 0, result.output
    # the suite runs the recipe on a tiny network for a few steps; the CLI path is the same
    monkeypatch.setattr(nsfp, "PAPER", replace(PAPER, hidden_layers=2, width=16, max_iterations=4))
    monkeypatch.setattr(nsfp, "FAST", replace(FAST, hidden_layers=2, width=16, max_iterations=4, fit_points=100))
    out = tmp_path / "out"
    result = runner.invoke(app, ["test", "--baseline", name, "--data", str(data / "val.h5"), "--points", "300",
                                 "--seed", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert name in result.output and "s / pair" in result.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["baseline"] == name and metrics["baseline_settings"] == asdict(settings_for(name, seed=2))
    assert metrics["seconds_per_pair"] > 0 and math.isfinite(metrics["metrics"]["EPE3D"])
    assert "ROE" not in metrics["metrics"]  # NSFP estimates no pose
