"""`egoflow test --repeats R`: R independent draws of the points, their mean and spread."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.evaluation import predictors, suite
from egoflow.nsfp import settings_for

runner = CliRunner()


@pytest.fixture(scope="module")
def data(tmp_path_factory, write_pairs):
    return write_pairs(tmp_path_factory.mktemp("pairs") / "pairs.h5", pairs=2, points=300)


def _metrics(folder):
    return json.loads((folder / "metrics.json").read_text())


def _options(data, out, seed):
    return suite.TestOptions(data=[data], out=out, points=120, seed=seed, renders=0)


@pytest.mark.parametrize("source", ["checkpoint", "icp", "zero", "nsfp"])
def test_the_mean_of_three_draws_is_the_mean_of_three_separate_runs(source, data, tmp_path, tiny_checkpoint,
                                                                   monkeypatch):
    # NSFP at its own settings takes minutes a pair on a CPU: a small network, a few steps, the run's seed
    small = lambda name, seed=0: replace(settings_for(name, seed), hidden_layers=2, width=16,  # noqa: E731
                                         max_iterations=5)
    monkeypatch.setattr(predictors, "settings_for", small)
    checkpoint = tiny_checkpoint(tmp_path / "tiny.ckpt") if source == "checkpoint" else None
    baseline = None if source == "checkpoint" else source
    suite.run_tests(_options(data, tmp_path / "three", 4), checkpoint, baseline=baseline, repeats=3)
    single = []
    for seed in (4, 5, 6):  # each its own evaluation, as `egoflow test --seed S` runs it
        suite.run_tests(_options(data, tmp_path / f"alone{seed}", seed), checkpoint, baseline=baseline)
        single.append(_metrics(tmp_path / f"alone{seed}"))
    together = _metrics(tmp_path / "three")
    assert together["repeats"] == 3 and [s["seed"] for s in together["seeds"]] == [4, 5, 6]
    assert set(together["metrics"]) == set(single[0]["metrics"])
    assert "EPE3D_dynamic" in together["metrics"]  # the class metrics take part too
    for key, value in together["metrics"].items():
        values = [s["metrics"][key] for s in single]
        assert value == pytest.approx(np.mean(values), rel=1e-12, abs=1e-15), key
        assert together["spread"][key]["std"] == pytest.approx(np.std(values, ddof=1), rel=1e-9, abs=1e-15), key
        assert (together["spread"][key]["min"], together["spread"][key]["max"]) == (min(values), max(values))
    assert len({s["metrics"]["EPE3D"] for s in single}) == 3  # the draws differ, so the mean is a real one
    for seed, alone in zip((4, 5, 6), single):
        draw = _metrics(tmp_path / "three" / f"seed{seed}")
        assert draw["metrics"] == alone["metrics"] and draw["seed"] == seed and draw["pairs"] == 2
        assert draw.get("baseline_settings") == alone.get("baseline_settings")
    assert together["pairs"] == 2
    with open(tmp_path / "three" / "per_pair.csv") as file:
        rows = list(csv.DictReader(file))
    assert [(r["seed"], r["pair_id"]) for r in rows] == [(str(s), p) for s in (4, 5, 6) for p in ("0000000", "0000001")]


def test_the_command_prints_the_spread_and_refuses_repeats_of_every_point(data, tmp_path):
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(data), "--points", "100",
                                 "--repeats", "2", "--seed", "1", "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert "mean over 2 draws" in result.output and "std" in result.output and "max" in result.output
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if p.is_dir()) == ["seed1", "seed2"]
    assert _metrics(tmp_path / "out")["spread"]["EPE3D"]["draws"] == 2
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(data), "--points", "all",
                                 "--repeats", "3", "--out", str(tmp_path / "every")])
    assert result.exit_code == 2 and "Invalid value for '--repeats'" in result.output
    assert not (tmp_path / "every").exists()


def test_a_single_evaluation_replaces_the_draws_of_an_earlier_one(data, tmp_path):
    out = tmp_path / "out"
    suite.run_tests(_options(data, out, 0), baseline="zero", repeats=2)
    suite.run_tests(_options(data, out, 0), baseline="zero")
    assert not (out / "seed0").exists() and not (out / "seed1").exists()
    assert "seeds" not in _metrics(out) and "spread" not in _metrics(out)
