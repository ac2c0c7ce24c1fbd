"""The command line parses arguments only: one error path, Enum and path checks by Typer, torch-free `prep`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import get_args

import pytest
import typer
from typer.testing import CliRunner

from egoflow.base.errors import EgoflowError
from egoflow.cli.app import app
from egoflow.cli.choices import Mode, Variant
from egoflow.cli.commands.test import parse_iters
from egoflow.cli.common import parse_points
from egoflow.data_prep.synthetic.kitti_tree import render_kitti_tree
from egoflow.data_prep.synthetic.flyingthings_tree import render_flyingthings_tree

runner = CliRunner()


def test_a_data_format_error_from_a_prep_command_is_one_line_and_exit_1(tmp_path):
    (tmp_path / "subset").mkdir()
    (tmp_path / "camera_data").mkdir()
    unused = tmp_path / "all_unused_files.txt"
    unused.write_text("TRAIN/A/0000/left/0006.png\nnot an entry\n")
    out = tmp_path / "out"
    result = runner.invoke(app, ["prep", "flyingthings", str(tmp_path / "subset"), "--camera-data",
                                 str(tmp_path / "camera_data"), "--unused-files", str(unused), "--out", str(out)])
    assert result.exit_code == 1
    assert result.output.splitlines() == [f"error: {unused}: line 2: expected e.g. "
                                          f"'TRAIN/A/0005/left/0006.png', got 'not an entry'"]
    assert not out.exists()


def test_a_misspelt_key_in_a_dataset_preset_is_named(tmp_path):
    preset = tmp_path / "mine.yaml"
    preset.write_text("camera: {focal: 105.0, cx: 47.5, cy: 26.5}\nmax_dpth: 20\n")
    for name in ("subset", "camera_data"):
        (tmp_path / name).mkdir()
    (tmp_path / "unused.txt").write_text("")
    result = runner.invoke(app, ["prep", "flyingthings", str(tmp_path / "subset"), "--camera-data",
                                 str(tmp_path / "camera_data"), "--unused-files", str(tmp_path / "unused.txt"),
                                 "--out", str(tmp_path / "out"), "--preset", str(preset)])
    assert result.exit_code == 1
    assert result.output.splitlines() == [f"error: {preset}: max_dpth: unknown key (did you mean max_depth?)"]


@pytest.mark.parametrize("args, option", [
    (["fit", "--data", "{data}", "--mode", "semi"], "--mode"),
    (["fit", "--data", "{data}", "--variant", "residual"], "--variant"),
    (["test", "--data", "{data}", "--baseline", "icq"], "--baseline"),
    (["prep", "flyingthings", "{dir}", "--camera-data", "{dir}", "--unused-files", "{data}", "--out", "{dir}",
      "--pose-pairing", "nearest"], "--pose-pairing"),
])
def test_typer_refuses_a_choice_outside_the_enum(tmp_path, args, option):
    data = tmp_path / "pairs.h5"
    data.write_bytes(b"")
    result = runner.invoke(app, [a.format(data=data, dir=tmp_path) for a in args])
    assert result.exit_code == 2
    assert f"Invalid value for '{option}'" in result.output and "is not one of" in result.output


def test_typer_checks_the_paths(tmp_path):
    result = runner.invoke(app, ["fit", "--data", str(tmp_path)])
    assert result.exit_code == 2 and f"'{tmp_path}' is a directory" in result.output
    missing = tmp_path / "a" / "long" / "path" / ("x" * 90) / "missing.h5"
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(missing)])
    assert result.exit_code == 2 and f"'{missing}' does not exist" in result.output  # on one line, unwrapped


def test_cli_choices_are_the_configurations():
    from egoflow.models.config import Variant as ConfigVariant
    from egoflow.training.config import TrainConfig

    assert {m.value for m in Mode} == set(get_args(TrainConfig.model_fields["mode"].annotation))
    assert {v.value for v in Variant} == set(get_args(ConfigVariant))


def test_points_and_iters_parsing():
    assert parse_points("all") is None and parse_points("ALL") is None and parse_points("8192") == 8192
    for bad in ("0", "-5", "1e3", "most"):
        with pytest.raises(typer.BadParameter, match="positive number of points or 'all'"):
            parse_points(bad)
    assert parse_iters(["1,5,10", "20"]) == [1, 5, 10, 20] and parse_iters([]) == []
    from egoflow.models.config import MAX_ITERS

    for bad in (["1,0"], [str(MAX_ITERS + 1)], ["5", "100000000"]):
        with pytest.raises(typer.BadParameter, match=f"expected integers K from 1 to {MAX_ITERS}"):
            parse_iters(bad)
    assert parse_iters([str(MAX_ITERS)]) == [MAX_ITERS]


def test_test_passes_points_and_seed_on(write_pairs, tmp_path, monkeypatch):
    import egoflow.evaluation.suite as testing

    data = write_pairs(tmp_path / "pairs.h5", pairs=2, points=300)
    given = []

    def capture(opts, *args, **kwargs):
        given.append((opts.points, opts.seed))
        raise EgoflowError("captured")  # stop before evaluating: only the parsing is under test

    monkeypatch.setattr(testing, "run_tests", capture)
    for extra in ([], ["--points", "100", "--seed", "3"], ["--points", "all"]):
        result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(data), *extra])
        assert result.exit_code == 1 and "captured" in result.output
    assert given == [(8192, 0), (100, 3), (None, 0)]  # 8192: the published protocol; all: every point


def test_points_all_evaluates_every_point(write_pairs, tmp_path):
    data = write_pairs(tmp_path / "pairs.h5", pairs=1, points=300)
    out = tmp_path / "out"
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(data), "--points", "all",
                                 "--out", str(out)])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["points"] == "all" and metrics["sampling"] == "every point"


def _imported_modules(stderr: str) -> set[str]:
    return {line.rsplit("|", 1)[1].strip() for line in stderr.splitlines() if line.startswith("import time:")}


def test_prep_commands_import_no_torch(tmp_path):
    """`python -X importtime` lists every module a command imported; torch (seconds of start-up) is not one."""
    render_flyingthings_tree(tmp_path / "raw", seed=0, size="small")
    kitti = render_kitti_tree(tmp_path / "kitti", seed=0, num_scenes=1).root
    raw, out = tmp_path / "raw", tmp_path / "out"
    commands = [["prep", "flyingthings", "--help"],
                ["prep", "flyingthings", str(raw / "subset"), "--camera-data", str(raw / "camera_data"),
                 "--unused-files", str(raw / "all_unused_files.txt"), "--out", str(out), "--split", "val",
                 "--limit", "2", "--workers", "0", "--preset", "flyingthings3d_small"],
                ["prep", "kitti", str(Path(kitti) / "data_scene_flow"), "--out", str(out), "--all-scenes"]]
    for args in commands:
        run = subprocess.run([sys.executable, "-X", "importtime", "-m", "egoflow.cli.app", *args], capture_output=True,
                             text=True)
        assert run.returncode == 0, run.stderr[-2000:]
        modules = _imported_modules(run.stderr)
        assert "typer" in modules  # the listing is real
        assert not {m for m in modules if m.split(".")[0] in ("torch", "lightning")}, args
    assert (out / "val.h5").is_file() and (out / "training.h5").is_file()


def test_a_failing_demo_step_stops_the_demo(tmp_path):
    from egoflow.cli.commands.demo import _run

    bad = tmp_path / "pairs.h5"
    bad.write_text("not HDF5")
    with pytest.raises(typer.Exit) as stop:
        _run(typer.Context(typer.main.get_command(app)), ["prep", "check", str(bad)])
    assert stop.value.exit_code == 1


def test_bench_names_are_a_choice():
    from egoflow.bench.registry import BENCHMARKS, resolve

    assert resolve("model") == ["models"] and resolve("all") == list(BENCHMARKS) and resolve("bcl") == ["bcl"]
    result = runner.invoke(app, ["bench", "lattic"])
    assert result.exit_code == 2 and "'lattic' is not one of" in result.output


def test_every_user_facing_error_is_an_egoflow_error():
    """cli/app.py catches EgoflowError alone: each error a user can cause must derive from it."""
    from egoflow.data_prep.errors import DataFormatError
    from egoflow.published_import import CheckpointImportError
    from egoflow.checkpoint_io import CheckpointError
    from egoflow.base.errors import ConfigError
    from egoflow.data.dataset import UnlabelledDataError
    from egoflow.lattice.packing import LatticeRangeError
    from egoflow.layers.published_weights import ReferenceStateDictError
    from egoflow.training.module import NonFiniteLossError
    from egoflow.training.run import TrainingError
    from egoflow.training.run_folder import RunFolderError

    for error in (DataFormatError, CheckpointImportError, CheckpointError, ConfigError, UnlabelledDataError,
                  LatticeRangeError, ReferenceStateDictError, NonFiniteLossError, TrainingError, RunFolderError):
        assert issubclass(error, EgoflowError), error
    assert issubclass(DataFormatError, ValueError) and issubclass(NonFiniteLossError, RuntimeError)  # as before
