"""The learning check: a tiny model overfits two batches of FlyingThings3D-like pairs below half of zero motion."""

from __future__ import annotations

import pytest
import yaml
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.training.config import resolve_run_config
from egoflow.training.learning_check import check_run_config, learning_check_config, run_learning_check
from egoflow.training.module import step_decay_factor
from egoflow.training.run import TrainerOptions

runner = CliRunner()
POINTS = 256


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    out = tmp_path_factory.mktemp("probe")
    result = runner.invoke(app, ["prep", "synthetic", str(out), "--scenes", "flyingthings", "--pairs", "6",
                                 "--seed", "7", "--points", "8192"])
    assert result.exit_code == 0, result.output
    return out / "train.h5"


def _config(steps: int, **train) -> dict:
    return resolve_run_config(model="tiny", train={"mode": "full", "max_steps": steps, "epochs": 100_000,
                                                   "batch_size": 2, "lr": 1e-3, "seed": 0, "log_every_steps": 1,
                                                   **train},
                              data={"num_points": POINTS}, model_overrides={"iters_train": 1, "iters_eval": 1})


def test_the_check_config_is_one_fixed_problem():
    config = _config(10)
    config["train"]["lr_decay"] = {"start_epoch": 2, "every_epochs": 1, "factor": 0.5}  # epoch = 2 steps here
    cfg = learning_check_config(config)
    assert cfg["data"]["augment"] is None and cfg["model"]["pose"]["dropout"] == 0.0
    assert cfg["data"]["stride"] == 1 and cfg["data"]["eval_num_points"] == POINTS
    decay = cfg["train"]["lr_decay"]
    assert all(step_decay_factor(epoch, decay["start_epoch"], decay["every_epochs"], decay["factor"]) == 1.0
               for epoch in range(200))  # the rate stays the configured one


@pytest.mark.slow
def test_a_tiny_model_learns_the_ego_motion_of_two_batches(probe, tmp_path):
    result = run_learning_check(_config(STEPS), probe, tmp_path / "run", batches=2,
                                trainer=TrainerOptions(accelerator="cpu", devices=1,
                                                       extra={"enable_progress_bar": False}))
    assert result.pairs == 4 and result.checked == ("ROE", "RLE")
    assert result.ratio("ROE") < 0.5 and result.ratio("RLE") < 0.5, (result.trained, result.zero)
    assert result.passed


def test_the_check_trains_the_experiment_it_is_given(tmp_path):
    recipe = check_run_config("cpu-hybrid-k5-moments")  # the config's model section survives the check's defaults
    assert recipe["model"]["pose"]["pooling"] == "moments" and recipe["model"]["name"] == "tiny"
    assert recipe["model"]["iters_train"] == 5 and recipe["train"]["mode"] == "hybrid"
    assert recipe["train"]["max_steps"] == 300
    given = check_run_config("cpu-hybrid-k5-moments", steps=7, train={"mode": "full", "lr": 2e-4, "batch_size": None},
                             model_overrides={"iters_train": 1, "iters_eval": 1})
    assert given["train"]["mode"] == "full" and given["train"]["lr"] == 2e-4 and given["train"]["max_steps"] == 7
    assert given["model"]["iters_train"] == 1 and given["model"]["pose"]["pooling"] == "moments"
    table = tmp_path / "table.yaml"  # a config whose model is a full width table keeps it whole
    widths = resolve_run_config(model="tiny")["model"]
    table.write_text(yaml.safe_dump({"model": widths}))
    assert check_run_config(table)["model"] == widths
    bare = check_run_config()  # no config: the check's own defaults, not the training defaults' paper model
    assert bare["model"]["name"] == "tiny" and bare["model"]["iters_train"] == 2 and bare["train"]["mode"] == "full"
    assert bare["train"]["lr"] == 1e-3 and bare["data"]["num_points"] == 512


def test_the_command_fails_when_nothing_was_learned(probe, tmp_path):
    result = runner.invoke(app, ["check-learning", "--data", str(probe), "--batches", "1", "--batch-size", "2",
                                 "--points", "64", "--iters", "1", "--steps", "1", "--out", str(tmp_path / "r")])
    assert result.exit_code == 1, result.output
    assert "learning check failed: ROE, RLE not at most 0.5 of zero motion after 1 steps" in result.output
    assert "zero motion" in result.output and (tmp_path / "r" / "logs" / "metrics.csv").exists()


def test_a_run_in_out_is_refused_naming_only_the_options_the_command_has(probe, tmp_path):
    """check-learning has --overwrite but no --resume: its refusal does not offer one (fit's does)."""
    out = tmp_path / "r"
    (out / "checkpoints").mkdir(parents=True)
    (out / "config.yaml").write_text("earlier: run\n")
    result = runner.invoke(app, ["check-learning", "--data", str(probe), "--steps", "1", "--points", "64",
                                 "--out", str(out)])
    assert result.exit_code == 1, result.output
    line = " ".join(result.output.split())
    assert f"{out}: holds another run (config.yaml, checkpoints); replace it with --overwrite" in line
    assert "--resume" not in line
    assert (out / "config.yaml").read_text() == "earlier: run\n" and sorted(p.name for p in out.iterdir()) == \
        ["checkpoints", "config.yaml"]
    fit = runner.invoke(app, ["fit", "--data", str(probe), "--model", "tiny", "--max-steps", "1", "--out", str(out)])
    assert fit.exit_code == 1 and "continue it with --resume" in " ".join(fit.output.split())


STEPS = 200


def test_a_bogus_accelerator_is_refused_before_any_work(probe, tmp_path):
    result = runner.invoke(app, ["check-learning", "--data", str(probe), "--accelerator", "bogus",
                                 "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "'bogus' is not one of" in result.output
    assert not (tmp_path / "r").exists()
