"""Shipped models: pretrained:NAME resolution, packaging a run, `egoflow pretrained`, and the models we ship."""

from __future__ import annotations

import json

import pytest
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.pretrained import catalogue
from egoflow.checkpoint_io import CheckpointError, load_checkpoint
from egoflow.training.shipping import ship, stage_summary
from egoflow.training.config import resolve_run_config
from egoflow.training.module import EgoFlowModule

runner = CliRunner()


@pytest.fixture
def shelf(tmp_path, monkeypatch):
    """An empty folder of shipped models instead of the package's own."""
    folder = tmp_path / "shelf"
    folder.mkdir()
    monkeypatch.setattr(catalogue, "folder", lambda: folder)
    return folder


def _run_dir(tmp_path, **model_overrides):
    config = resolve_run_config(model="tiny", train={"mode": "hybrid"}, data={"num_points": 64},
                                model_overrides=model_overrides or None)
    module = EgoFlowModule(config)
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "test").mkdir()
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": {"config": config}, "global_step": 7,
                "optimizer_states": [{"state": {0: {"exp_avg": torch.zeros(1000)}}}]},
               run / "checkpoints" / "last.ckpt")
    (run / "test" / "metrics.json").write_text(json.dumps({"metrics": {"EPE3D": 0.5, "ROE": 1.0}, "points": 64,
                                                           "seed": 0, "iters": 2}))
    (run / "test-8192").mkdir()
    (run / "test-8192" / "metrics.json").write_text(json.dumps({"metrics": {"EPE3D": 0.25}, "points": 8192,
                                                                "seed": 0, "iters": 2}))
    return run, module


def test_ship_resolve_and_list(tmp_path, shelf):
    run, module = _run_dir(tmp_path)
    shipped = ship(run, "toy", "ft-hybrid-k5-conv", "40 toy pairs", "10 toy pairs")
    assert catalogue.names() == ["toy"]
    assert catalogue.resolve("pretrained:toy") == shelf / "toy.ckpt" == shipped.checkpoint
    assert catalogue.resolve("some/file.ckpt").as_posix() == "some/file.ckpt"
    ckpt = load_checkpoint("pretrained:toy")  # the one safe reader understands the prefix
    assert "optimizer_states" not in ckpt and ckpt["global_step"] == 7
    for key, value in module.state_dict().items():
        torch.testing.assert_close(ckpt["state_dict"][key], value)
    card = catalogue.get("toy").card
    assert card["metrics"]["EPE3D"] == 0.5 and card["trained_on"] == "40 toy pairs" and card["mode"] == "hybrid"
    assert card["evaluations"] == [{"protocol": {"points": 64, "seed": 0, "iters": 2, "sampling": None},
                                    "metrics": {"EPE3D": 0.5, "ROE": 1.0}}] and card["baselines"] == {}

    listed = runner.invoke(app, ["pretrained", "--names"])
    assert listed.exit_code == 0 and listed.output.split() == ["toy"]
    table = runner.invoke(app, ["pretrained"])
    assert table.exit_code == 0 and "toy" in table.output and "0.500" in table.output


def _lines_at(columns: int, *args: str) -> list[str]:
    """`egoflow pretrained ARGS` in a terminal of that many columns (rich reads COLUMNS at start-up)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "COLUMNS": str(columns), "PYTHONPATH": str(root)}
    done = subprocess.run([sys.executable, "-m", "egoflow.cli.app", "pretrained", *args], capture_output=True, text=True,
                          env=env, cwd=root, check=True)
    return done.stdout.splitlines()


@pytest.mark.parametrize("columns", [80, 100])
def test_the_list_reads_in_a_narrow_terminal(columns):
    lines = _lines_at(columns)
    assert lines and max(len(line) for line in lines) <= columns
    for name in catalogue.names():  # each name whole on one line, its headline EPE3D beside it
        row = next(line for line in lines if name in line)
        assert f"{catalogue.get(name).card['metrics']['EPE3D']:.3f}" in row
    header = next(line for line in lines if "what it is" in line)
    assert "EPE3D [m]" in header  # the unit survives (not read as markup)
    words = [cell.strip() for line in lines for cell in line.split("│")[1:-1] if cell.strip()]
    assert all(len(word) >= 3 for word in words), "a cell was cut into slivers"


def test_wide_and_json_show_every_field(tmp_path, shelf, monkeypatch):
    from rich.console import Console

    from egoflow.cli.commands import pretrained as command

    run, _ = _run_dir(tmp_path)
    card = ship(run, "a-model-with-a-long-name", "ft-hybrid-k5-conv", "40 toy pairs [seed 3]", "10 toy pairs").card
    monkeypatch.setattr(command, "console", Console(width=80))
    short = runner.invoke(app, ["pretrained"])
    assert short.exit_code == 0 and max(map(len, short.output.splitlines())) <= 80
    assert "a-model-with-a-long-name" in short.output and "40 toy pairs" not in short.output
    wide = runner.invoke(app, ["pretrained", "--wide"])
    row = next(line for line in wide.output.splitlines() if "a-model-with-a-long-name" in line)
    assert "40 toy pairs [seed 3]" in row and "0.5000" in row and "1.0000" in row  # one line, every column
    listed = runner.invoke(app, ["pretrained", "--json"])
    assert listed.exit_code == 0 and json.loads(listed.output) == [card]
    both = runner.invoke(app, ["pretrained", "--json", "--wide"])
    assert both.exit_code == 2 and "at most one of" in both.output


def test_card_holds_every_protocol_its_baselines_and_budget(tmp_path, shelf):
    run, _ = _run_dir(tmp_path)
    icp = tmp_path / "icp.json"
    icp.write_text(json.dumps({"metrics": {"EPE3D": 0.4}, "points": 8192, "seed": 0, "iters": None}))
    card = ship(run, "toy", "ft-hybrid-k5", "a", "b", tests=("test-8192", "test"), baselines={"icp": [icp]},
                wall_minutes=99.96).card
    assert card["protocol"]["points"] == 8192 and card["metrics"] == {"EPE3D": 0.25}  # the first is the headline
    assert [e["protocol"]["points"] for e in card["evaluations"]] == [8192, 64]
    assert card["baselines"]["icp"][0]["metrics"]["EPE3D"] == 0.4 and card["training"]["wall_minutes"] == 100.0
    assert json.loads((shelf / "toy.json").read_text()) == card


def test_card_budget_defaults_to_the_checkpoints_training_timer(tmp_path, shelf):
    run, _ = _run_dir(tmp_path)
    assert "wall_minutes" not in ship(run, "toy", "ft-hybrid-k5", "a", "b").card["training"]  # no timer kept
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)
    ckpt["callbacks"] = {"Timer": {"time_elapsed": {"train": 6786.0, "validate": 26.0}}}
    torch.save(ckpt, run / "checkpoints" / "last.ckpt")
    assert ship(run, "toy", "ft-hybrid-k5", "a", "b").card["training"]["wall_minutes"] == 113.1


def test_card_of_a_second_stage_lists_the_first_and_sums_the_budget(tmp_path, shelf):
    run, _ = _run_dir(tmp_path)
    first = stage_summary(run, "cpu-hybrid-k5-moments", wall_minutes=60.04)
    assert first == {"config_name": "cpu-hybrid-k5-moments", "steps": 7, "lr": 1.0e-4, "batch_size": 1, "points": 64,
                     "seed": 0, "refine": resolve_run_config()["train"]["refine"], "wall_minutes": 60.0}
    training = ship(run, "toy", "cpu-hybrid-k5-moments-ft8192", "a", "b", wall_minutes=59.96,
                    earlier_stages=[first]).card["training"]
    assert training["earlier_stages"] == [first] and training["steps"] == 7
    assert training["total_wall_minutes"] == 120.0
    untimed = ship(run, "toy", "x", "a", "b", earlier_stages=[first]).card["training"]  # this stage has no timer
    assert untimed["earlier_stages"] == [first] and "total_wall_minutes" not in untimed


def test_card_names_a_pose_descriptor_other_than_the_papers(tmp_path, shelf):
    assert ship(_run_dir(tmp_path)[0], "toy", "ft-hybrid-k5", "a", "b").card["model"] == "tiny decomposed, K=2"
    run, _ = _run_dir(tmp_path / "moments", pose={"pooling": "moments"})
    card = ship(run, "toy2", "cpu-hybrid-k5-moments", "a", "b").card
    assert card["model"] == "tiny decomposed, K=2, pose descriptor pooling moments"


def test_card_names_the_parts_whose_widths_are_not_the_presets(tmp_path, shelf):
    wider = {"fc": [128], "scales": [{"factor": 3.0, "down": [16]}, {"factor": 2.0, "down": [16]},
                                     {"factor": 1.0, "down": [16], "corr": {"patch": [8], "out": [16]}}]}
    run, _ = _run_dir(tmp_path, pose={"pooling": "moments", **wider})
    card = ship(run, "toy", "cpu-hybrid-k5-moments-pose16", "a", "b").card
    assert card["model"] == "tiny decomposed, K=2, pose descriptor pooling moments, pose widths other than tiny's"
    assert card["widths"]["pose"]["fc"] == [128] and list(card["widths"]) == ["pose"]
    assert [s["down"] for s in card["widths"]["pose"]["scales"]] == [[16], [16], [16]]
    assert "widths" not in ship(_run_dir(tmp_path / "plain")[0], "toy2", "x", "a", "b").card


def test_unknown_names_are_one_line_errors(shelf):
    with pytest.raises(catalogue.PretrainedError, match="pretrained:nope: no such shipped model"):
        catalogue.resolve("pretrained:nope")
    with pytest.raises(CheckpointError):
        load_checkpoint(shelf / "missing.ckpt")
    result = runner.invoke(app, ["test", "pretrained:nope", "--data", str(shelf)])
    assert result.exit_code != 0


@pytest.mark.parametrize("name", catalogue.names())
def test_every_shipped_model_loads_offline_and_is_small(name):
    from egoflow.training.run import load_module

    shipped = catalogue.get(name)
    assert shipped.checkpoint.stat().st_size <= 5 * 1024 * 1024
    module = load_module(f"pretrained:{name}")
    out = module(torch.rand(1, 128, 3) * 5, torch.rand(1, 128, 3) * 5)
    assert out.flow.shape == (1, 128, 3) and torch.isfinite(out.flow).all()
    assert {"trained_on", "evaluated_on", "metrics", "config_name"} <= set(shipped.card)
