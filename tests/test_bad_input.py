"""Bad input as a new user gives it: one line naming the option or the file and the problem, exit 2 for an
option refused before any work, exit 1 for bad data, configuration or checkpoints found while working, no
traceback, and nothing written or changed that the command was not asked to replace."""

from __future__ import annotations

import csv
import hashlib
import re
import shutil

import lightning.pytorch  # noqa: F401  (its log handler binds the stderr of its import: this process's, not
import numpy as np         # that of one CliRunner call, closed by the next, which would log a "Traceback")
import pytest
import torch
import yaml
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter
from egoflow.checkpoint_io import load_checkpoint

runner = CliRunner()
pytestmark = pytest.mark.usefixtures("one_thread")

FIT = ["fit", "--model", "tiny", "--mode", "full", "--points", "64", "--batch-size", "2", "--workers", "0",
       "--stride", "1", "--iters", "1", "--accelerator", "cpu", "--devices", "1"]
PROJ = np.array([[100.0, 0, 50, 0], [0, 100.0, 30, 0], [0, 0, 1, 0]])


def _error_line(result) -> str:
    """The one error line of a refused command (click's ``Error:`` for options, ours ``error:``)."""
    assert "Traceback" not in result.output, result.output
    errors = [line for line in result.output.splitlines() if line.lower().startswith("error:")]
    assert len(errors) == 1, result.output
    return errors[0]


def _snapshot(folder) -> dict:
    """Every entry under ``folder``: a file's bytes and mtime, a folder's presence."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns) if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def _write(path, pairs=4, points=600, *, labelled=True, depth_shift=0.0, seed=0):
    rng = np.random.default_rng(seed)
    with PairWriter(path, dataset="synthetic", split="train", created_by="test") as writer:
        for i in range(pairs):
            pc1 = rng.uniform([-5, -2, 1], [5, 2, 30], size=(points, 3)).astype(np.float32)
            pc1[:, 2] += depth_shift
            motion = np.float32([0.2, 0.0, -0.4])
            writer.write(PairRecord(pair_id=f"{i:07d}", pc1=pc1, flow=np.broadcast_to(motion, pc1.shape).copy()
                                    if labelled else None, pc2=None if labelled else pc1 + motion,
                                    source=f"pair {i}", proj=PROJ, image_size=(60, 100)))
    return path


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("data") / "train.h5")


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory, pairs):
    """A real run of two steps (one epoch): config.yaml, logs/metrics.csv, checkpoints/{epoch=*, last}.ckpt."""
    run = tmp_path_factory.mktemp("runs") / "run"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "2", "--out", str(run)])
    assert result.exit_code == 0, result.output
    return run


@pytest.fixture
def run_copy(trained_run, tmp_path):
    copy = tmp_path / "existing"
    shutil.copytree(trained_run, copy)
    return copy


# --- options: exit 2, nothing written ----------------------------------------------------------------

@pytest.mark.parametrize("args, option", [
    (["--points", "0"], "--points"), (["--lr", "-1"], "--lr"), (["--batch-size", "0"], "--batch-size"),
    (["--max-steps", "0"], "--max-steps"), (["--iters", "0"], "--iters"), (["--workers", "-1"], "--workers"),
    (["--precision", "7"], "--precision"), (["--max-minutes", "-1"], "--max-minutes"),
    (["--accelerator", "bogus"], "--accelerator"), (["--strategy", "bogus"], "--strategy"),
    (["--devices", "0"], "--devices"), (["--config", "no-such-experiment"], "--config"),
    (["--model", "no-such-model"], "--model"), (["--model", "missing.yaml"], "--model"),
    (["--num-nodes", "0"], "--num-nodes"),
])
def test_fit_option_errors_exit_2_naming_the_option(pairs, tmp_path, args, option):
    out = tmp_path / "run"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--out", str(out)] + args)
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{option}'" in _error_line(result)
    assert not out.exists()


@pytest.mark.parametrize("where", ["file", "below a file"])
def test_fit_out_that_is_a_file_exits_2(pairs, tmp_path, where):
    (tmp_path / "notes.txt").write_text("keep me")
    out = tmp_path / "notes.txt" if where == "file" else tmp_path / "notes.txt" / "run"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--out", str(out)])
    assert result.exit_code == 2 and "'--out'" in _error_line(result) and "is a file" in result.output
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_fit_resume_and_overwrite_together_exit_2(pairs, run_copy):
    before = _snapshot(run_copy)
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--out", str(run_copy), "--overwrite",
                                       "--resume", str(run_copy / "checkpoints" / "last.ckpt")])
    assert result.exit_code == 2 and "--resume" in _error_line(result)
    assert _snapshot(run_copy) == before


# --- fit: bad data named, exit 1, no half-made run folder ---------------------------------------------

def _bad_data(kind: str, tmp_path):
    path = tmp_path / f"{kind}.h5"
    if kind == "text":
        path.write_text("not HDF5\n")
    elif kind == "truncated":
        good = _write(tmp_path / "good.h5")
        path.write_bytes(good.read_bytes()[:20000])
    elif kind == "foreign":
        import h5py

        with h5py.File(path, "w") as f:
            f.attrs["schema"] = "something.else"
    elif kind == "unlabelled":
        _write(path, labelled=False)
    return path


@pytest.mark.parametrize("kind, words", [
    ("text", "not a readable HDF5 file"), ("truncated", "not a readable HDF5 file"),
    ("foreign", "not an egoflow pair file"),
    ("unlabelled", "mode 'full' needs ground-truth flow, but 4 pair(s) have none"),
])
def test_bad_training_data_is_named_before_the_run_folder_is_made(tmp_path, kind, words):
    data, out = _bad_data(kind, tmp_path), tmp_path / "runs" / "new"
    result = runner.invoke(app, FIT + ["--data", str(data), "--out", str(out)])
    assert result.exit_code == 1, result.output
    line = _error_line(result)
    assert line.startswith(f"error: {data}: ") and words in line
    assert not (tmp_path / "runs").exists()
    assert "best checkpoint" not in result.output


def test_fewer_pairs_than_a_batch_exits_1_and_writes_nothing(tmp_path):
    data, out = _write(tmp_path / "two.h5", pairs=2), tmp_path / "run"
    result = runner.invoke(app, FIT + ["--data", str(data), "--stride", "4", "--out", str(out)])
    assert result.exit_code == 1, result.output
    line = _error_line(result)
    assert str(data) in line and "1 with --stride 4 to train on" in line and "no training batch" in line
    assert not out.exists() and "best checkpoint" not in result.output


def test_a_run_that_trains_no_step_exits_1_and_leaves_no_folder(pairs, tmp_path, monkeypatch):
    """Whatever stops Lightning before its first step (a time budget, no batches), fit does not report
    a checkpoint that does not exist."""
    import lightning

    monkeypatch.setattr(lightning.Trainer, "fit", lambda self, *args, **kwargs: None)
    out = tmp_path / "run"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--out", str(out), "--max-minutes", "0.001"])
    assert result.exit_code == 1, result.output
    assert "no training step ran" in _error_line(result) and "--max-minutes 0.001" in result.output
    assert "best checkpoint" not in result.output and not out.exists()


# --- fit: an existing run is never lost ---------------------------------------------------------------

@pytest.mark.parametrize("case", ["no flag", "overwrite, bad data", "resume, another model",
                                  "resume, nothing left to train", "overwrite, fails while training",
                                  "resume, fails while training", "resume, checkpoint of another run"])
def test_existing_run_unchanged_after_a_failed_fit(pairs, run_copy, tmp_path, trained_run, case):
    last = run_copy / "checkpoints" / "last.ckpt"
    far = _write(tmp_path / "far.h5", depth_shift=100.0)  # no point nearer than 35 m: fails at the first batch
    args, words = {
        "no flag": (["--data", str(pairs)], "holds another run"),
        "overwrite, bad data": (["--data", str(_bad_data("text", tmp_path)), "--model", "small", "--overwrite"],
                                "not a readable HDF5 file"),
        "resume, another model": (["--data", str(pairs), "--model", "small", "--resume", str(last)],
                                  "weights do not fit the model of this run"),
        "resume, nothing left to train": (["--data", str(pairs), "--max-steps", "2", "--resume", str(last)],
                                          "already at step 2"),
        "overwrite, fails while training": (["--data", str(far), "--overwrite"], "no point nearer than 35"),
        "resume, fails while training": (["--data", str(far), "--max-steps", "4", "--resume", str(last)],
                                         "no point nearer than 35"),
        "resume, checkpoint of another run": (["--data", str(pairs), "--max-steps", "4", "--resume",
                                               str(trained_run / "checkpoints" / "last.ckpt")],
                                              "holds another run than the one"),
    }[case]
    before = _snapshot(run_copy)
    result = runner.invoke(app, FIT + ["--out", str(run_copy)] + args)
    assert result.exit_code == 1, result.output
    assert words in _error_line(result)
    assert _snapshot(run_copy) == before  # bytes, mtimes and entries: config.yaml, logs/metrics.csv, checkpoints


def test_overwrite_replaces_the_whole_run(pairs, run_copy):
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "1", "--out", str(run_copy),
                                       "--overwrite"])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (run_copy / "checkpoints").iterdir())
    assert names == ["epoch=000-step=000001.ckpt", "last.ckpt"]  # no last-v1.ckpt beside an old last.ckpt
    assert load_checkpoint(run_copy / "checkpoints" / "last.ckpt")["global_step"] == 1
    assert sorted(p.name for p in run_copy.iterdir()) == ["checkpoints", "config.yaml", "logs"]  # nothing kept aside


def test_resume_continues_the_metrics_log(pairs, run_copy):
    log = run_copy / "logs" / "metrics.csv"
    with open(log, newline="") as f:
        old_rows = [{k: v for k, v in row.items() if v} for row in csv.DictReader(f)]
    assert old_rows
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "4", "--out", str(run_copy),
                                       "--resume", str(run_copy / "checkpoints" / "last.ckpt")])
    assert result.exit_code == 0, result.output
    with open(log, newline="") as f:
        rows = [{k: v for k, v in row.items() if v} for row in csv.DictReader(f)]
    assert rows[:len(old_rows)] == old_rows and len(rows) > len(old_rows)
    assert load_checkpoint(run_copy / "checkpoints" / "last.ckpt")["global_step"] == 4
    assert not [p.name for p in (run_copy / "checkpoints").iterdir() if "-v" in p.name]  # no last-v1.ckpt


@pytest.mark.parametrize("at_step, saved", [(0, False), (3, True)])
def test_ctrl_c_in_fit_exits_130_and_names_the_checkpoint_to_resume(pairs, tmp_path, monkeypatch, at_step, saved):
    import signal

    from egoflow.training.module import EgoFlowModule

    original = EgoFlowModule.training_step

    def interrupted(self, batch, batch_idx):
        if self.global_step == at_step:
            raise KeyboardInterrupt
        return original(self, batch, batch_idx)

    monkeypatch.setattr(EgoFlowModule, "training_step", interrupted)
    handler = signal.getsignal(signal.SIGINT)
    out = tmp_path / "run"
    try:
        result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "6", "--out", str(out)])
    finally:
        signal.signal(signal.SIGINT, handler)  # Lightning ignores further Ctrl-Cs while it shuts down
    assert result.exit_code == 130, result.output
    line = " ".join(_error_line(result).split())
    if saved:  # an epoch is 2 steps: its checkpoint continues the run
        assert line.endswith(f"--resume {out / 'checkpoints' / 'last.ckpt'}"), line
        assert load_checkpoint(out / "checkpoints" / "last.ckpt")["global_step"] == 2
    else:
        assert "nothing was saved" in line and not out.exists()


def test_a_run_stopped_between_validations_keeps_its_last_steps(pairs, tmp_path):
    out = tmp_path / "run"  # 2 steps an epoch, validated after each: step 3 is past the last validation
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--val", str(pairs), "--max-steps", "3",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert load_checkpoint(out / "checkpoints" / "last.ckpt")["global_step"] == 3
    best = [p for p in (out / "checkpoints").iterdir() if p.name.startswith("best-")]
    assert len(best) == 1 and load_checkpoint(best[0])["global_step"] == 2  # the best is a validated one


def test_an_interrupted_run_resumes_from_its_latest_epoch_when_validation_stops_improving(pairs, tmp_path,
                                                                                          monkeypatch):
    import signal

    from egoflow.training.module import EgoFlowModule

    steps, validate = EgoFlowModule.training_step, EgoFlowModule.validation_step

    def interrupted(self, batch, batch_idx):
        if self.global_step == 5:  # in the third epoch, after two validations
            raise KeyboardInterrupt
        return steps(self, batch, batch_idx)

    def worsening(self, batch, batch_idx):  # the monitored EPE3D (a mean of what is logged) rises with each validation
        validate(self, batch, batch_idx)
        self.log("val/EPE3D", 1000.0 * self.global_step, batch_size=1, sync_dist=True, prog_bar=True)

    monkeypatch.setattr(EgoFlowModule, "training_step", interrupted)
    monkeypatch.setattr(EgoFlowModule, "validation_step", worsening)
    handler = signal.getsignal(signal.SIGINT)
    out = tmp_path / "run"  # 2 steps an epoch, validated after each
    try:
        result = runner.invoke(app, FIT + ["--data", str(pairs), "--val", str(pairs), "--max-steps", "8",
                                           "--out", str(out)])
    finally:
        signal.signal(signal.SIGINT, handler)
    assert result.exit_code == 130, result.output
    assert load_checkpoint(out / "checkpoints" / "last.ckpt")["global_step"] == 4
    best = [p for p in (out / "checkpoints").iterdir() if p.name.startswith("best-")]
    assert len(best) == 1 and load_checkpoint(best[0])["global_step"] == 2


def test_unlabelled_validation_monitors_the_self_supervised_loss(pairs, tmp_path):
    val, out = _write(tmp_path / "unlabelled.h5", pairs=2, labelled=False, seed=3), tmp_path / "run"
    result = runner.invoke(app, FIT + ["--mode", "self", "--data", str(pairs), "--val", str(val), "--max-steps", "2",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    best = result.output.split("best checkpoint:")[1].split()[0]
    assert best.endswith(".ckpt") and "best-epoch=000" in best and (out / "checkpoints" / best.split("/")[-1]).is_file()
    callbacks = load_checkpoint(out / "checkpoints" / "last.ckpt")["callbacks"]
    assert [state["monitor"] for name, state in callbacks.items() if name.startswith("ModelCheckpoint")] == \
        ["val/loss_total", None]  # the best checkpoint's, and the latest state's (last.ckpt)


# --- checkpoints ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mismatched_checkpoint(tmp_path_factory, tiny_checkpoint):
    """A checkpoint whose weights are not those of the model its stored config describes."""
    path = tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "mismatched.ckpt")
    payload = torch.load(path, weights_only=True)
    name = next(iter(payload["state_dict"]))
    payload["state_dict"][name] = torch.zeros(3, 1, 7)
    torch.save(payload, path)
    return path


def test_a_checkpoint_whose_weights_do_not_fit_its_config_is_one_line(mismatched_checkpoint, pairs, tmp_path):
    np.save(tmp_path / "pc.npy", np.random.default_rng(0).uniform(1, 10, (300, 3)).astype(np.float32))
    for args in (["test", str(mismatched_checkpoint), "--data", str(pairs), "--out", str(tmp_path / "t")],
                 ["predict", str(mismatched_checkpoint), str(tmp_path / "pc.npy"), str(tmp_path / "pc.npy"),
                  "--out", str(tmp_path / "p.npz")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 1, result.output
        line = _error_line(result)
        assert str(mismatched_checkpoint) in line and "weights do not fit the model its stored config" in line
    assert not (tmp_path / "t").exists() and not (tmp_path / "p.npz").exists()


@pytest.mark.parametrize("content, words", [
    (b"just text\n", "neither a zip archive nor a pickle"), (b"", "an empty file"),
    ("truncated", "not a readable torch checkpoint"),
])
def test_a_checkpoint_that_is_not_one_is_named(tiny_checkpoint, pairs, tmp_path, content, words):
    path = tmp_path / "model.ckpt"
    if content == "truncated":
        whole = tiny_checkpoint(tmp_path / "whole.ckpt").read_bytes()
        path.write_bytes(whole[:len(whole) // 2])
    else:
        path.write_bytes(content)
    result = runner.invoke(app, ["test", str(path), "--data", str(pairs), "--out", str(tmp_path / "t")])
    assert result.exit_code == 1 and words in _error_line(result) and str(path) in result.output
    assert not (tmp_path / "t").exists()


def test_fit_init_from_a_model_of_another_width_is_one_line(pairs, tmp_path):
    from egoflow.training.config import resolve_run_config
    from egoflow.training.module import EgoFlowModule

    small = tmp_path / "small.ckpt"
    torch.save({"state_dict": EgoFlowModule(resolve_run_config(model="small")).state_dict()}, small)
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--init", str(small), "--out", str(tmp_path / "r")])
    assert result.exit_code == 1 and "weights do not fit this model" in _error_line(result)
    assert "in the file" in result.output and not (tmp_path / "r").exists()


def test_fit_records_its_init_checkpoint_and_keeps_the_record_across_resume(pairs, trained_run, tmp_path):
    source = trained_run / "checkpoints" / "last.ckpt"
    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    run = tmp_path / "r"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "2", "--init", str(source),
                                       "--out", str(run)])
    assert result.exit_code == 0, result.output
    for steps in (2, 4):  # the new run, then the same run resumed without --init
        if steps > 2:
            result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", str(steps), "--out", str(run),
                                               "--resume", str(run / "checkpoints" / "last.ckpt")])
            assert result.exit_code == 0, result.output
        recorded = yaml.safe_load((run / "config.yaml").read_text())["train"]
        last = load_checkpoint(run / "checkpoints" / "last.ckpt")
        stored = last["hyper_parameters"]["config"]["train"]
        assert last["global_step"] == steps
        assert (recorded["init"], recorded["init_sha256"]) == (str(source), digest)
        assert (stored["init"], stored["init_sha256"]) == (str(source), digest)


def test_fit_init_and_resume_together_exit_2(pairs, run_copy):
    before = _snapshot(run_copy)
    last = run_copy / "checkpoints" / "last.ckpt"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--out", str(run_copy), "--init", str(last),
                                       "--resume", str(last)])
    assert result.exit_code == 2 and "--init" in _error_line(result)
    assert _snapshot(run_copy) == before


def test_fit_starts_from_the_init_a_config_names_and_refuses_a_digest_the_file_lacks(pairs, trained_run, tmp_path):
    source = trained_run / "checkpoints" / "last.ckpt"
    config = tmp_path / "from-init.yaml"
    config.write_text(f"train:\n  init: {source}\n  init_sha256: {'ab' * 32}\n")
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--config", str(config), "--out", str(tmp_path / "r")])
    assert result.exit_code == 1 and "SHA-256" in _error_line(result) and str(source) in result.output
    assert not (tmp_path / "r").exists()
    # Without a digest, the config's checkpoint is where the run starts.
    config.write_text(f"train:\n  init: {source}\n")
    run = tmp_path / "from-config"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--config", str(config), "--max-steps", "1",
                                       "--seed", "1", "--out", str(run)])  # not the source's seed (0)
    assert result.exit_code == 0, result.output
    recorded = yaml.safe_load((run / "config.yaml").read_text())["train"]
    assert recorded["init_sha256"] == hashlib.sha256(source.read_bytes()).hexdigest()
    start, after = (load_checkpoint(path)["state_dict"] for path in (source, run / "checkpoints" / "last.ckpt"))
    assert max(float((after[k] - v).abs().max()) for k, v in start.items()) < 1e-3  # one Adam step of lr 1e-4


def test_fit_resume_from_a_weights_only_checkpoint_is_refused(pairs, tiny_checkpoint, tmp_path):
    weights = tiny_checkpoint(tmp_path / "weights.ckpt")
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--resume", str(weights), "--out", str(tmp_path / "r")])
    assert result.exit_code == 1 and "no trainer state to resume" in _error_line(result)
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without a GPU")
def test_fit_on_a_gpu_the_machine_lacks_is_one_line(pairs, tmp_path):
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--accelerator", "gpu", "--out", str(tmp_path / "r")])
    assert result.exit_code == 1 and "--accelerator gpu" in _error_line(result)
    assert not (tmp_path / "r").exists()


# --- test and predict ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, tiny_checkpoint):
    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt")


@pytest.fixture
def clouds(tmp_path):
    rng = np.random.default_rng(0)
    pc1 = rng.uniform([-5, -2, 1], [5, 2, 30], (300, 3)).astype(np.float32)
    np.save(tmp_path / "pc1.npy", pc1)
    np.save(tmp_path / "pc2.npy", pc1 + np.float32([0.1, 0, 0.3]))
    (tmp_path / "notes.txt").write_text("keep me")
    (tmp_path / "folder.npz").mkdir()
    return tmp_path / "pc1.npy", tmp_path / "pc2.npy"


@pytest.mark.parametrize("command, args, option", [
    ("test", ["--device", "bogus"], "--device"), ("test", ["--out", "{tmp}/notes.txt"], "--out"),
    ("test", ["--out", "{tmp}/notes.txt/t"], "--out"), ("test", ["--points", "0"], "--points"),
    ("test", ["--limit", "0"], "--limit"), ("test", ["--iters", "0"], "--iters"),
    ("predict", ["--device", "bogus"], "--device"), ("predict", ["--out", "{tmp}/folder.npz"], "--out"),
    ("predict", ["--out", "{tmp}/notes.txt/p.npz"], "--out"), ("predict", ["--points", "2"], "--points"),
    ("test", ["--device", "cpu:9"], "--device"), ("predict", ["--device", "cpu:1"], "--device"),
    ("test", ["--iters", "5,101"], "--iters"), ("predict", ["--iters", "100000000"], "--iters"),
    ("predict", ["--iters", "-1"], "--iters"), ("test", ["--seed", "-1"], "--seed"),
    ("predict", ["--seed", str(2 ** 32)], "--seed"),
])
def test_test_and_predict_option_errors_exit_2(checkpoint, pairs, clouds, tmp_path, monkeypatch, command, args,
                                               option):
    import egoflow.api

    def no_model(*a, **k):
        raise AssertionError("the model was loaded")

    monkeypatch.setattr(egoflow.api, "load_model", no_model)
    base = ["test", str(checkpoint), "--data", str(pairs), "--out", str(tmp_path / "t")] if command == "test" else \
        ["predict", str(checkpoint), *map(str, clouds), "--out", str(tmp_path / "p.npz")]
    result = runner.invoke(app, base + [a.format(tmp=tmp_path) for a in args])
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{option}'" in _error_line(result)
    assert (tmp_path / "notes.txt").read_text() == "keep me"
    assert not (tmp_path / "t").exists() and not (tmp_path / "p.npz").exists()


@pytest.mark.parametrize("command, args, option", [
    ("check-learning", ["--iters", "1000"], "--iters"), ("check-learning", ["--iters", "101"], "--iters"),
    ("check-learning", ["--points", "0"], "--points"), ("check-learning", ["--lr", "nan"], "--lr"),
    ("view", ["--iters", "101"], "--iters"), ("view", ["--iters", "0"], "--iters"),
    ("import-checkpoint", ["--iters-train", "101"], "--iters-train"),
    ("import-checkpoint", ["--iters-eval", "1000"], "--iters-eval"),
    ("fit", ["--iters", "101"], "--iters"), ("fit", ["--iters-eval", "1000"], "--iters-eval"),
    ("check-learning", ["--points", "1000000000"], "--points"), ("fit", ["--points", str(2 ** 20 + 1)], "--points"),
    ("fit", ["--seed", "-1"], "--seed"), ("check-learning", ["--seed", str(2 ** 40)], "--seed"),
    ("view", ["--seed", str(2 ** 70)], "--seed"),
])
def test_every_k_seed_and_training_point_count_is_bounded_as_an_option(checkpoint, pairs, tmp_path, command, args, option):
    """A K (or other number) outside what the schema allows is the option's problem (exit 2, named), in
    every command that takes one, never a configuration error of the command line (exit 1)."""
    out = tmp_path / "out"
    base = {"check-learning": ["check-learning", "--data", str(pairs), "--out", str(out)],
            "view": ["view", str(checkpoint), "--data", str(pairs), "--out", str(out)],
            "import-checkpoint": ["import-checkpoint", str(checkpoint), str(out), "--model", "tiny"],
            "fit": FIT + ["--data", str(pairs), "--out", str(out)]}[command]
    result = runner.invoke(app, base + args)
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{option}'" in _error_line(result)
    assert not out.exists()


def test_test_without_checkpoint_or_baseline_exits_2(pairs, tmp_path):
    result = runner.invoke(app, ["test", "--data", str(pairs), "--out", str(tmp_path / "t")])
    assert result.exit_code == 2 and "--baseline" in _error_line(result)


@pytest.mark.parametrize("which, code, words", [
    ("missing", 2, "does not exist"), ("folder", 2, "is a directory"), ("text", 1, "not a readable .npy array"),
])
def test_predict_checks_its_clouds_before_loading_the_model(checkpoint, clouds, tmp_path, monkeypatch, which, code,
                                                            words):
    import egoflow.api

    def no_model(*a, **k):
        raise AssertionError("the model was loaded")

    monkeypatch.setattr(egoflow.api, "load_model", no_model)
    bad = tmp_path / "bad.npy"
    if which == "folder":
        bad.mkdir()
    elif which == "text":
        bad.write_text("x y z\n")
    result = runner.invoke(app, ["predict", str(checkpoint), str(clouds[0]), str(bad), "--out",
                                 str(tmp_path / "p.npz")])
    assert result.exit_code == code, result.output
    assert words in _error_line(result) and "bad.npy" in result.output
    assert not (tmp_path / "p.npz").exists()


def test_predict_on_a_bad_pair_file_does_not_load_the_model(checkpoint, tmp_path, monkeypatch):
    import egoflow.api

    monkeypatch.setattr(egoflow.api, "load_model", lambda *a, **k: pytest.fail("the model was loaded"))
    data = _bad_data("truncated", tmp_path)
    result = runner.invoke(app, ["predict", str(checkpoint), "--data", str(data), "--out", str(tmp_path / "p.h5")])
    assert result.exit_code == 1 and str(data) in _error_line(result)
    assert not (tmp_path / "p.h5").exists()


# --- prep ----------------------------------------------------------------------------------------------

def test_prep_check_of_a_folder_says_it_is_a_folder(tmp_path):
    result = runner.invoke(app, ["prep", "check", str(tmp_path)])
    assert result.exit_code == 2
    assert _error_line(result) == f"Error: Invalid value for 'FILE': {tmp_path}: is a folder, not an HDF5 file"


def test_hplflownet_float64_cloud_names_the_dtype_and_leaves_no_folder(tmp_path):
    cloud = np.random.default_rng(0).uniform(-10, -1, (100, 3))
    for split in ("train", "val"):
        folder = tmp_path / "root" / split / "0000000"
        folder.mkdir(parents=True)
        np.save(folder / "pc1.npy", cloud.astype(np.float32))
        np.save(folder / "pc2.npy", cloud if split == "train" else cloud.astype(np.float32))
    out = tmp_path / "out" / "ft3d"
    result = runner.invoke(app, ["prep", "hplflownet", str(tmp_path / "root"), "--dataset", "flyingthings3d",
                                 "--out", str(out)])
    assert result.exit_code == 1, result.output
    bad = tmp_path / "root" / "train" / "0000000" / "pc2.npy"
    assert _error_line(result) == f"error: {bad}: dtype float64, expected float32"
    assert not (tmp_path / "out").exists()


def test_hplflownet_overwrite_on_bad_input_keeps_the_earlier_output(tmp_path):
    cloud = np.random.default_rng(0).uniform(-10, -1, (100, 3)).astype(np.float32)
    for split in ("train", "val"):
        folder = tmp_path / "root" / split / "0000000"
        folder.mkdir(parents=True)
        np.save(folder / "pc1.npy", cloud)
        np.save(folder / "pc2.npy", cloud)
    out = tmp_path / "out"
    args = ["prep", "hplflownet", str(tmp_path / "root"), "--dataset", "flyingthings3d", "--out", str(out)]
    assert runner.invoke(app, args).exit_code == 0
    before = _snapshot(out)
    np.save(tmp_path / "root" / "val" / "0000000" / "pc2.npy", cloud.astype(np.float64))
    result = runner.invoke(app, args + ["--overwrite"])
    assert result.exit_code == 1 and "dtype float64" in _error_line(result)
    assert _snapshot(out) == before


@pytest.mark.parametrize("args, empty", [(["--pairs", "1"], "val.h5"),
                                         (["--pairs", "2", "--val-fraction", "0.9"], "train.h5")])
def test_prep_synthetic_refuses_a_split_without_pairs(tmp_path, args, empty):
    out = tmp_path / "synth"
    result = runner.invoke(app, ["prep", "synthetic", str(out), "--points", "300"] + args)
    assert result.exit_code == 2
    line = _error_line(result)
    assert "Invalid value for '--pairs'" in line and f"leave {empty} without a pair" in line
    assert not out.exists()


def test_prep_synthetic_without_a_val_share_writes_train_only(tmp_path):
    out = tmp_path / "synth"
    result = runner.invoke(app, ["prep", "synthetic", str(out), "--pairs", "1", "--points", "300",
                                 "--val-fraction", "0"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["train.h5"]
    assert runner.invoke(app, ["prep", "check", str(out / "train.h5")]).exit_code == 0


# --- the other commands' outputs -------------------------------------------------------------------------

@pytest.mark.parametrize("args, option", [
    (["demo", "--out", "{tmp}/notes.txt"], "--out"),
    (["bench", "lattice", "--json", "{tmp}/notes.txt/rows.json"], "--json"),
    (["bench", "lattice", "--device", "bogus"], "--device"),
    (["import-checkpoint", "{tmp}/notes.txt", "{tmp}/notes.txt/out.ckpt"], "output"),
    (["import-checkpoint", "{tmp}/notes.txt", "{tmp}/out.ckpt", "--model", "no-such-model"], "--model"),
])
def test_outputs_below_a_file_and_unknown_names_exit_2_before_any_work(tmp_path, args, option):
    (tmp_path / "notes.txt").write_text("keep me")
    result = runner.invoke(app, [a.format(tmp=tmp_path) for a in args])
    assert result.exit_code == 2 and f"Invalid value for '{option}'" in _error_line(result)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_import_checkpoint_of_an_egoflow_checkpoint_says_so(checkpoint, tmp_path):
    out = tmp_path / "again.ckpt"
    result = runner.invoke(app, ["import-checkpoint", str(checkpoint), str(out), "--model", "tiny"])
    assert result.exit_code == 1 and "already an egoflow checkpoint" in _error_line(result)
    assert not out.exists()


# --- a checkpoint argument that names nothing to load ------------------------------------------------------

@pytest.mark.parametrize("command", ["test", "predict"])
@pytest.mark.parametrize("given, words", [("pretrained:nosuch", "pretrained:nosuch: no such shipped model"),
                                          ("/dev/null", "/dev/null: not a regular file"),
                                          ("{tmp}", "is a folder, not a file")])
def test_a_checkpoint_argument_that_is_no_checkpoint_file_exits_2(pairs, clouds, tmp_path, command, given, words):
    given = given.format(tmp=tmp_path)
    base = ["test", given, "--data", str(pairs), "--out", str(tmp_path / "t")] if command == "test" else \
        ["predict", given, *map(str, clouds), "--out", str(tmp_path / "p.npz")]
    result = runner.invoke(app, base)
    assert result.exit_code == 2, result.output
    line = _error_line(result)
    assert "Invalid value for" in line and words in line
    assert not (tmp_path / "t").exists() and not (tmp_path / "p.npz").exists()


def test_a_checkpoint_with_non_finite_weights_is_named_by_every_reader(checkpoint, pairs, clouds, tmp_path):
    saved = torch.load(checkpoint, weights_only=True)
    names = [k for k, v in saved["state_dict"].items() if v.is_floating_point()]
    saved["state_dict"][names[0]] = torch.full_like(saved["state_dict"][names[0]], float("nan"))
    saved["state_dict"][names[-1]] = saved["state_dict"][names[-1]].clone().fill_(float("inf"))
    broken = tmp_path / "diverged.ckpt"
    torch.save(saved, broken)
    runs = {
        "test": ["test", str(broken), "--data", str(pairs), "--points", "64", "--out", str(tmp_path / "t")],
        "predict": ["predict", str(broken), *map(str, clouds), "--out", str(tmp_path / "p.npz")],
        "fit --init": FIT + ["--data", str(pairs), "--init", str(broken), "--out", str(tmp_path / "run")],
    }
    for command, args in runs.items():
        result = runner.invoke(app, args)
        assert result.exit_code == 1, (command, result.output)
        line = _error_line(result)
        assert line.startswith(f"error: {broken}: 2 weight tensor(s) hold NaN or infinite values"), (command, line)
        assert names[0].removeprefix("model.") in line  # the network's own name for the tensor, or the module's
    assert not (tmp_path / "t").exists() and not (tmp_path / "p.npz").exists() and not (tmp_path / "run").exists()


# --- a pair whose arrays prep check reports is refused by every command that reads pairs -----------------

def _replace(group, name, value):
    del group[name]
    group[name] = value


def _break_pair(kind: str):
    """A change to one stored pair, made with h5py as a foreign tool would, and the problem prep check names."""
    def scaled_pose(g):
        pose = g["pose"][()]
        pose[:3, :3] *= 1.01
        _replace(g, "pose", pose)

    def set_value(name, row, value, dtype=np.float32):
        def change(g):
            array = g[name][()].astype(dtype)
            array[row] = value
            _replace(g, name, array)
        return change

    return {
        "short flow": (lambda g: _replace(g, "flow", g["flow"][:-5]), "flow has 295 rows, expected 300"),
        "two-column pc1": (lambda g: _replace(g, "pc1", g["pc1"][:, :2]), "pc1 has shape (300, 2), expected (N, 3)"),
        "NaN pose": (set_value("pose", (0, 3), np.nan, np.float64), "pose has non-finite values"),
        "3x3 pose": (lambda g: _replace(g, "pose", np.eye(3)), "pose has shape (3, 3), expected (4, 4)"),
        "no rotation": (scaled_pose, "pose rotation is not orthonormal"),
        "1e30 coordinate": (set_value("pc1", 7, 1e30), "pc1 has 1 row(s) with a value beyond ±1e+06"),
        "1e7 flow": (set_value("flow", 3, [1e7, 0, 0]), "flow has 1 row(s) with a value beyond ±1e+06"),
        "NaN flow": (set_value("flow", slice(None), np.nan), "flow has 300 non-finite row(s)"),
        "inf pc2": (lambda g: g.create_dataset("pc2", data=np.full((50, 3), np.inf, np.float32)),
                    "pc2 has 50 non-finite row(s)"),
        "float64 pc1": (lambda g: _replace(g, "pc1", g["pc1"][()].astype(np.float64)),
                        "pc1 has dtype float64, expected float32"),
        "short mask": (lambda g: g.create_dataset("static", data=np.ones(10, bool)),
                       "mask 'static' has shape (10,), expected (300,)"),
    }[kind]


BAD_PAIRS = ["short flow", "two-column pc1", "NaN pose", "3x3 pose", "no rotation", "1e30 coordinate", "1e7 flow",
             "NaN flow", "inf pc2", "float64 pc1", "short mask"]


@pytest.fixture(scope="module")
def posed_pairs(tmp_path_factory, write_pairs):
    return write_pairs(tmp_path_factory.mktemp("posed") / "pairs.h5", pairs=4, points=300)


def _with_bad_pair(posed_pairs, tmp_path, kind: str, index: int):
    import h5py

    path = tmp_path / "bad.h5"
    shutil.copy(posed_pairs, path)
    change, words = _break_pair(kind)
    with h5py.File(path, "r+") as f:
        change(f["pairs"][f"{index:07d}"])
    return path, f"pair {index:07d}: ", words


@pytest.mark.parametrize("index", [0, 2], ids=["first pair", "third pair"])
@pytest.mark.parametrize("kind", BAD_PAIRS)
def test_test_refuses_the_pair_prep_check_reports(checkpoint, posed_pairs, tmp_path, kind, index):
    path, pair, words = _with_bad_pair(posed_pairs, tmp_path, kind, index)
    checked = runner.invoke(app, ["prep", "check", str(path)])
    assert checked.exit_code == 1 and f"problem: {pair}{words}" in checked.output, checked.output
    result = runner.invoke(app, ["test", str(checkpoint), "--data", str(path), "--points", "64",
                                 "--out", str(tmp_path / "t")])
    assert result.exit_code == 1, result.output
    assert _error_line(result).startswith(f"error: {path}: {pair}{words}")
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize("kind", ["short flow", "3x3 pose", "1e30 coordinate", "NaN flow"])
def test_predict_data_refuses_a_bad_pair_and_writes_nothing(checkpoint, posed_pairs, tmp_path, kind):
    path, pair, words = _with_bad_pair(posed_pairs, tmp_path, kind, 1)
    result = runner.invoke(app, ["predict", str(checkpoint), "--data", str(path), "--out", str(tmp_path / "p.h5")])
    assert result.exit_code == 1, result.output
    assert _error_line(result).startswith(f"error: {path}: {pair}{words}")
    assert not (tmp_path / "p.h5").exists()


@pytest.mark.parametrize("kind", ["short flow", "3x3 pose", "NaN pose", "two-column pc1"])
def test_fit_refuses_a_bad_pair_and_leaves_no_run_folder(posed_pairs, tmp_path, kind):
    path, pair, words = _with_bad_pair(posed_pairs, tmp_path, kind, 0)
    out = tmp_path / "run"
    result = runner.invoke(app, FIT + ["--data", str(path), "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert _error_line(result).startswith(f"error: {path}: {pair}{words}")
    assert not out.exists()


# --- scoring: a metric that is not finite, a limit that leaves nothing -------------------------------------

@pytest.mark.parametrize("index", [0, 2], ids=["first pair", "third pair"])
@pytest.mark.parametrize("broken, metric", [("flow", "EPE3D"), ("pose", "ROE")])
def test_a_non_finite_metric_names_the_file_the_pair_and_the_metric(posed_pairs, index, broken, metric):
    """A prediction holding NaN yields metrics that are NaN; they are one EgoflowError naming the pair and
    the metric, not a bare ValueError (and never a mean that hides them)."""
    from egoflow.metrics import NonFiniteMetricError
    from egoflow.evaluation.harness import evaluate
    from egoflow.evaluation.loading import eval_dataset
    from egoflow.base.protocol import MAX_DEPTH_M
    from egoflow.base.errors import EgoflowError

    dataset = eval_dataset([posed_pairs], 64, MAX_DEPTH_M, seed=0)
    calls = []

    def nan_at_index(pc1, pc2):
        flow, pose = torch.zeros_like(pc1), torch.eye(4, dtype=torch.float32)[None]
        if len(calls) == index:
            flow, pose = (flow * float("nan"), pose) if broken == "flow" else (flow, pose * float("nan"))
        calls.append(1)
        return flow, pose

    with pytest.raises(NonFiniteMetricError) as caught:
        evaluate("K=1", nan_at_index, dataset, progress=False)
    assert isinstance(caught.value, EgoflowError)
    message = str(caught.value)
    assert message.startswith(f"{dataset.pair_name(index)}: metric ") and metric in message, message
    assert "\n" not in message and len(calls) == index + 1


@pytest.mark.parametrize("limit", [0, -3])
def test_a_limit_that_leaves_no_pair_names_the_file(posed_pairs, limit):
    from egoflow.data_prep.errors import DataFormatError
    from egoflow.evaluation.loading import eval_dataset
    from egoflow.base.protocol import MAX_DEPTH_M

    with pytest.raises(DataFormatError, match=rf"^{re.escape(str(posed_pairs))}: a limit of {limit} pairs leaves "
                                              "nothing to evaluate$"):
        eval_dataset([posed_pairs], 64, MAX_DEPTH_M, seed=0, limit=limit)


@pytest.mark.parametrize("split", ["--data", "--val"])
@pytest.mark.parametrize("kind", ["NaN pose", "short flow"])
def test_a_bad_pair_read_in_a_worker_process_is_one_line(posed_pairs, pairs, tmp_path, kind, split):
    """A DataLoader worker hands its exception on as a traceback's text: the pair's error still reaches the
    user as its one line, for training and validation pairs."""
    path, pair, words = _with_bad_pair(posed_pairs, tmp_path, kind, 0)
    data = ["--data", str(path)] if split == "--data" else ["--data", str(pairs), "--val", str(path)]
    out = tmp_path / "run"
    result = runner.invoke(app, FIT + data + ["--workers", "1", "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and "worker process" not in result.output
    assert _error_line(result).startswith(f"error: {path}: {pair}{words}")
    assert not out.exists()
