"""What commands write: never over one of their own inputs, nowhere they cannot write, under no name that is
not UTF-8 (all refused before any work); every pair of a file scored or the command fails naming the pair;
checkpoints renamed into place from their own folder; one evaluation's files per `test --out`."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import lightning.pytorch  # noqa: F401  (binds its log handler to this process's stderr; see test_bad_input)
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.io.point_files import write_ply
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter

runner = CliRunner()
pytestmark = pytest.mark.usefixtures("one_thread")
PROJ = np.array([[100.0, 0, 50, 0], [0, 100.0, 30, 0], [0, 0, 1, 0]])
FIT = ["fit", "--model", "tiny", "--mode", "full", "--points", "64", "--batch-size", "2", "--workers", "0",
       "--stride", "1", "--iters", "1", "--accelerator", "cpu", "--devices", "1"]
UNWRITABLE = "/proc/egoflow-out"  # /proc takes no new files, for the superuser neither


def _error_line(result) -> str:
    assert "Traceback" not in result.output, result.output
    errors = [line for line in result.output.splitlines() if line.lower().startswith("error:")]
    assert len(errors) == 1, result.output
    return errors[0]


def _snapshot(folder) -> dict:
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns) if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def _write(path, pairs=4, points=300, seed=0):
    rng = np.random.default_rng(seed)
    with PairWriter(path, dataset="synthetic", split="train", created_by="test") as writer:
        for i in range(pairs):
            pc1 = rng.uniform([-5, -2, 1], [5, 2, 30], size=(points, 3)).astype(np.float32)
            writer.write(PairRecord(pair_id=f"{i:07d}", pc1=pc1, flow=np.full_like(pc1, 0.2), source=f"pair {i}",
                                    proj=PROJ, image_size=(60, 100)))
    return path


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("data") / "pairs.h5")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, tiny_checkpoint):
    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt")


@pytest.fixture
def no_model(monkeypatch):
    import egoflow.api
    import egoflow.evaluation.suite

    monkeypatch.setattr(egoflow.api, "load_model", lambda *a, **k: pytest.fail("the model was loaded"))
    monkeypatch.setattr(egoflow.evaluation.suite, "load_network", lambda *a, **k: pytest.fail("loaded"))


# --- an output never replaces an input --------------------------------------------------------------------

def _spellings(path, how: str):
    """Another path to the same file ``path``."""
    if how == "same":
        return path
    if how == "dotted":
        return path.parent / "." / ".." / path.parent.name / path.name
    other = path.parent / f"other-{how}{path.suffix}"
    if how == "hardlink":
        os.link(path, other)
    else:
        other.symlink_to(path)
    return other


@pytest.mark.parametrize("how", ["same", "dotted", "hardlink", "symlink"])
def test_predict_never_writes_over_its_pair_file(checkpoint, pairs, tmp_path, no_model, how):
    data = shutil.copy(pairs, tmp_path / "pairs.h5")
    before = (tmp_path / "pairs.h5").read_bytes()
    out = _spellings(tmp_path / "pairs.h5", how)
    result = runner.invoke(app, ["predict", str(checkpoint), "--data", str(data), "--out", str(out)])
    assert result.exit_code == 2, result.output
    line = _error_line(result)
    assert "Invalid value for '--out'" in line and "never replaces an input" in line
    assert (tmp_path / "pairs.h5").read_bytes() == before


@pytest.mark.parametrize("which", [0, 1])
@pytest.mark.parametrize("how", ["same", "hardlink", "symlink"])
def test_predict_never_writes_over_either_cloud(checkpoint, tmp_path, no_model, which, how):
    rng = np.random.default_rng(0)
    write_ply(tmp_path / "a.ply", rng.uniform(1, 10, (200, 3)).astype(np.float32))
    np.save(tmp_path / "b.npy", rng.uniform(1, 10, (200, 3)).astype(np.float32))
    if which == 1:
        write_ply(tmp_path / "b.ply", np.load(tmp_path / "b.npy"))
    clouds = [tmp_path / "a.ply", tmp_path / ("b.ply" if which else "b.npy")]
    out = _spellings(clouds[which], how)
    before = _snapshot(tmp_path)
    result = runner.invoke(app, ["predict", str(checkpoint), *map(str, clouds), "--out", str(out)])
    assert result.exit_code == 2 and "never replaces an input" in _error_line(result)
    assert _snapshot(tmp_path) == before


def test_predict_into_another_file_beside_its_input_works(checkpoint, pairs, tmp_path):
    result = runner.invoke(app, ["predict", str(checkpoint), "--data", str(pairs), "--points", "64",
                                 "--out", str(tmp_path / "pred.h5")])
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "pred.h5") as file:
        assert len(file["pairs"]) == 4


def test_test_never_replaces_an_input_among_its_outputs(checkpoint, pairs, tmp_path, no_model):
    out = tmp_path / "report"
    out.mkdir()
    data = shutil.copy(pairs, out / "predictions.h5")  # `test --save-predictions` writes this name
    before = _snapshot(tmp_path)
    result = runner.invoke(app, ["test", str(checkpoint), "--data", str(data), "--out", str(out),
                                 "--save-predictions"])
    assert result.exit_code == 2 and "never replaces an input" in _error_line(result)
    os.link(pairs, out / "K1")  # a hard link under a name the evaluation replaces (a folder of --iters 1,5)
    result = runner.invoke(app, ["test", str(checkpoint), "--data", str(pairs), "--out", str(out)])
    assert result.exit_code == 2 and "never replaces an input" in _error_line(result)
    os.unlink(out / "K1")
    assert _snapshot(tmp_path) == before


def test_view_never_replaces_an_input_among_its_pages(checkpoint, pairs, tmp_path, monkeypatch):
    _no_work(monkeypatch)
    out = tmp_path / "pages"
    out.mkdir()
    data = shutil.copy(pairs, out / "view_0000000.html")  # the name of the first pair's page
    before = _snapshot(tmp_path)
    result = runner.invoke(app, ["view", str(checkpoint), "--data", str(data), "--out", str(out)])
    assert result.exit_code == 2 and "never replaces an input" in _error_line(result)
    assert _snapshot(tmp_path) == before


def test_fit_overwrite_never_replaces_its_data_or_init(pairs, checkpoint, tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    data = shutil.copy(pairs, run / "checkpoints" / "train.h5")
    init = shutil.copy(checkpoint, run / "checkpoints" / "start.ckpt")
    before = _snapshot(tmp_path)
    for extra in (["--data", str(data)], ["--data", str(pairs), "--init", str(init)]):
        result = runner.invoke(app, FIT + extra + ["--max-steps", "1", "--out", str(run), "--overwrite"])
        assert result.exit_code == 2, result.output
        assert "Invalid value for '--out'" in _error_line(result) and "never replaces an input" in result.output
    assert _snapshot(tmp_path) == before


def test_prep_and_import_never_replace_an_input(checkpoint, tmp_path):
    (tmp_path / "kitti").mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "training.h5").write_text("0\n1\n")  # the mapping, under the name the conversion writes
    source = tmp_path / "published.pth.tar"
    source.write_bytes(b"not read")
    os.link(source, tmp_path / "linked.ckpt")
    before = _snapshot(tmp_path)
    result = runner.invoke(app, ["prep", "kitti", str(tmp_path / "kitti"), "--mapping", str(out / "training.h5"),
                                 "--out", str(out)])
    assert result.exit_code == 2 and "never replaces an input" in _error_line(result)
    result = runner.invoke(app, ["import-checkpoint", str(source), str(tmp_path / "linked.ckpt")])
    assert result.exit_code == 2 and "never replaces an input" in _error_line(result)
    assert _snapshot(tmp_path) == before


# --- an output that cannot be written, or whose name is not UTF-8: refused before any work -----------------

def _no_work(monkeypatch):
    import egoflow.cli.commands.bench
    import egoflow.evaluation.pair_view
    import egoflow.training.learning_check
    import egoflow.training.run

    monkeypatch.setattr(egoflow.training.run, "fit", lambda *a, **k: pytest.fail("training started"))
    monkeypatch.setattr(egoflow.training.learning_check, "run_learning_check",
                        lambda *a, **k: pytest.fail("training started"))
    monkeypatch.setattr(egoflow.cli.commands.bench, "run_benchmarks", lambda *a, **k: pytest.fail("bench started"))
    monkeypatch.setattr(egoflow.evaluation.pair_view, "write_views", lambda *a, **k: pytest.fail("view started"))


def _commands(checkpoint, pairs, tmp_path, out):
    np.save(tmp_path / "c.npy", np.random.default_rng(0).uniform(1, 10, (200, 3)).astype(np.float32))
    return {
        "predict": ["predict", str(checkpoint), str(tmp_path / "c.npy"), str(tmp_path / "c.npy"),
                    "--out", f"{out}/p.npz"],
        "predict --data": ["predict", str(checkpoint), "--data", str(pairs), "--out", f"{out}/p.h5"],
        "test": ["test", str(checkpoint), "--data", str(pairs), "--out", f"{out}/t"],
        "fit": FIT + ["--data", str(pairs), "--max-steps", "1", "--out", f"{out}/run"],
        "prep synthetic": ["prep", "synthetic", f"{out}/synth", "--pairs", "2", "--points", "300"],
        "import-checkpoint": ["import-checkpoint", str(checkpoint), f"{out}/x.ckpt"],
        "check-learning": ["check-learning", "--data", str(pairs), "--steps", "1", "--out", f"{out}/check"],
        "bench --json": ["bench", "lattice", "--quick", "--repeats", "1", "--json", f"{out}/rows.json"],
        "demo": ["demo", "--out", f"{out}/demo"],
        "view": ["view", str(checkpoint), "--data", str(pairs), "--out", f"{out}/view"],
    }


@pytest.mark.parametrize("command", ["predict", "predict --data", "test", "fit", "prep synthetic",
                                     "import-checkpoint", "check-learning", "bench --json", "demo", "view"])
def test_an_out_that_cannot_be_written_is_one_line_before_any_work(checkpoint, pairs, tmp_path, no_model,
                                                                   monkeypatch, command):
    _no_work(monkeypatch)
    result = runner.invoke(app, _commands(checkpoint, pairs, tmp_path, UNWRITABLE)[command])
    assert result.exit_code == 1, result.output
    line = _error_line(result)
    assert line.startswith(f"error: {UNWRITABLE}/") and "cannot write there (/proc:" in line


@pytest.mark.skipif(os.geteuid() == 0, reason="the superuser writes into a read-only folder")
def test_a_read_only_folder_is_refused(checkpoint, pairs, tmp_path, no_model):
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    try:
        result = runner.invoke(app, _commands(checkpoint, pairs, tmp_path, tmp_path / "ro")["predict"])
        assert result.exit_code == 1 and "cannot write there" in _error_line(result)
    finally:
        (tmp_path / "ro").chmod(0o755)


@pytest.mark.parametrize("command", ["predict", "test", "fit", "prep synthetic", "import-checkpoint",
                                     "check-learning", "demo", "view"])
def test_a_name_that_is_not_utf8_is_refused_before_any_work(checkpoint, pairs, tmp_path, no_model, monkeypatch,
                                                            command):
    _no_work(monkeypatch)
    odd = tmp_path / os.fsdecode(b"caf\xe9")  # Latin-1, not UTF-8
    args = _commands(checkpoint, pairs, tmp_path, odd)[command]
    before = sorted(os.listdir(tmp_path))
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    line = _error_line(result)
    assert "not valid UTF-8" in line and "caf\\xe9" in line
    assert sorted(os.listdir(tmp_path)) == before


def test_an_input_name_that_is_not_utf8_is_refused(checkpoint, pairs, tmp_path, no_model):
    odd = shutil.copy(pairs, tmp_path / os.fsdecode(b"pairs-\xff.h5"))
    result = runner.invoke(app, ["predict", str(checkpoint), "--data", str(odd), "--out", str(tmp_path / "p.h5")])
    assert result.exit_code == 2 and "pairs-\\xff.h5: the file name is not valid UTF-8" in _error_line(result)
    assert not (tmp_path / "p.h5").exists()


# --- a bad pair never reads as the end of the data ---------------------------------------------------------

def _with_bad_pair(path, pair: int, name: str, shape: tuple[int, ...]):
    _write(path, pairs=10)
    with h5py.File(path, "a") as file:
        group = file["pairs"][f"{pair:07d}"]
        if name in group:
            del group[name]
        group.create_dataset(name, data=np.ones(shape, np.float32))
    return path


BAD_PAIRS = [("pc2", (10, 2)), ("pc1", (300, 2)), ("pc2", (10,))]


@pytest.mark.parametrize("name, shape", BAD_PAIRS)
def test_iterating_a_data_set_fails_at_a_bad_pair(tmp_path, name, shape):
    from egoflow.evaluation.loading import eval_dataset
    from egoflow.base.errors import EgoflowError
    from egoflow.base.protocol import MAX_DEPTH_M

    dataset = eval_dataset([_with_bad_pair(tmp_path / "bad.h5", 5, name, shape)], 64, MAX_DEPTH_M, seed=0)
    seen = []
    with pytest.raises(EgoflowError, match="0000005") as err:
        for sample in dataset:
            seen.append(sample["pair_id"])
    assert str(tmp_path / "bad.h5") in str(err.value)
    assert seen == [f"{i:07d}" for i in range(5)]


@pytest.mark.parametrize("name, shape", BAD_PAIRS[:2])
def test_test_and_predict_fail_naming_the_bad_pair(checkpoint, tmp_path, name, shape):
    data = _with_bad_pair(tmp_path / "bad.h5", 5, name, shape)
    for args, out in ((["test", "--baseline", "zero"], tmp_path / "t"),
                      (["predict", str(checkpoint)], tmp_path / "p.h5")):
        result = runner.invoke(app, args + ["--data", str(data), "--points", "64", "--out", str(out)])
        assert result.exit_code == 1, result.output
        line = _error_line(result)
        assert str(data) in line and "0000005" in line
        assert not out.exists()


# --- checkpoints: written in their own folder, renamed into place ------------------------------------------

def test_a_checkpoint_is_renamed_into_place_from_its_own_folder(tmp_path, monkeypatch):
    import tempfile

    from egoflow.training.run import _SafeCheckpointIO

    elsewhere = tmp_path / "tmp"  # the system's temporary folder, standing in for another file system
    elsewhere.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(elsewhere))
    monkeypatch.setenv("TMPDIR", str(elsewhere))
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    io = _SafeCheckpointIO(trust=False)
    io.save_checkpoint({"global_step": 1, "w": torch.ones(3)}, last)
    inode = last.stat().st_ino
    seen = []
    real_save = torch.save

    def spy(obj, f, *a, **k):
        seen.append((os.path.dirname(os.readlink(f"/proc/self/fd/{f.fileno()}")), os.stat(last).st_ino))
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", spy)
    io.save_checkpoint({"global_step": 2, "w": torch.zeros(3)}, last)
    assert seen == [(str(last.parent), inode)]  # while writing, last.ckpt is still the old file
    assert last.stat().st_ino != inode and not list(elsewhere.iterdir())
    assert torch.load(last, weights_only=True)["global_step"] == 2
    assert sorted(p.name for p in last.parent.iterdir()) == ["last.ckpt"]


def test_a_failed_checkpoint_write_leaves_the_old_one_whole(tmp_path, monkeypatch):
    from egoflow.checkpoint_io import save_checkpoint

    path = tmp_path / "last.ckpt"
    save_checkpoint({"global_step": 1}, path)
    before = path.read_bytes()

    def killed(obj, f, *a, **k):
        f.write(b"half a checkpoint")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", killed)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint({"global_step": 2}, path)
    assert path.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["last.ckpt"]


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_an_atomic_checkpoint_has_the_mode_a_plain_save_gives(tmp_path, mask):
    from egoflow.checkpoint_io import save_checkpoint

    old = os.umask(mask)
    try:
        save_checkpoint({"global_step": 1}, tmp_path / "atomic.ckpt")
        torch.save({"global_step": 1}, tmp_path / "plain.ckpt")
    finally:
        os.umask(old)
    mode = lambda name: (tmp_path / name).stat().st_mode & 0o777  # noqa: E731
    assert mode("atomic.ckpt") == mode("plain.ckpt") == 0o666 & ~mask


def test_fit_saves_every_checkpoint_through_the_atomic_writer_without_a_doubled_word(pairs, tmp_path,
                                                                                      monkeypatch):
    import egoflow.training.run

    saved, real = [], egoflow.training.run.save_checkpoint
    monkeypatch.setattr(egoflow.training.run, "save_checkpoint",
                        lambda checkpoint, path: (saved.append(os.path.basename(path)), real(checkpoint, path)))
    run = tmp_path / "run"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "2", "--out", str(run)])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert names == ["epoch=000-step=000002.ckpt", "last.ckpt"] and sorted(set(saved)) == names


def test_a_run_saved_under_the_older_checkpoint_name_resumes(pairs, tmp_path):
    run = tmp_path / "run"
    assert runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "2", "--out", str(run)]).exit_code == 0
    checkpoints = run / "checkpoints"
    new, old = checkpoints / "epoch=000-step=000002.ckpt", checkpoints / "epoch-epoch=000-step=000002.ckpt"
    new.rename(old)  # as runs saved with the name "epoch-{epoch}-{step}" hold it, and their callback state
    last = torch.load(checkpoints / "last.ckpt", weights_only=True)
    for state in last["callbacks"].values():
        for key, value in state.items():
            if value == str(new):
                state[key] = str(old)
    torch.save(last, checkpoints / "last.ckpt")
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "4", "--out", str(run),
                                       "--resume", str(checkpoints / "last.ckpt")])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in checkpoints.iterdir()) == ["epoch=001-step=000004.ckpt", "last.ckpt"]
    assert torch.load(checkpoints / "last.ckpt", weights_only=True)["global_step"] == 4


# --- test --out holds one evaluation ----------------------------------------------------------------------

def test_a_reused_test_out_holds_only_the_latest_evaluation(checkpoint, pairs, tmp_path):
    out = tmp_path / "report"
    common = ["--data", str(pairs), "--points", "64", "--out", str(out)]
    result = runner.invoke(app, ["test", str(checkpoint), "--iters", "1,2", "--save-predictions", *common])
    assert result.exit_code == 0, result.output
    assert {"K1", "K2", "epe3d_histogram.png"} <= {p.name for p in out.iterdir()}
    assert (out / "K2" / "predictions.h5").is_file()
    (out / "notes.txt").write_text("mine")
    result = runner.invoke(app, ["test", "--baseline", "zero", *common])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["epe3d_histogram.png", "metrics.json", "notes.txt", "per_pair.csv", "point_errors.npy",
                     "render_0000000.png", "render_0000001.png"]
    assert json.loads((out / "metrics.json").read_text())["baseline"] == "zero"
    assert (out / "notes.txt").read_text() == "mine"


def test_a_failed_test_leaves_the_earlier_evaluation_as_it_was(pairs, tmp_path):
    out = tmp_path / "report"
    assert runner.invoke(app, ["test", "--baseline", "zero", "--data", str(pairs), "--points", "64",
                               "--out", str(out)]).exit_code == 0
    before = _snapshot(out)
    bad = _with_bad_pair(tmp_path / "bad.h5", 5, "pc2", (10, 2))
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(bad), "--points", "64",
                                 "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert _snapshot(out) == before


@pytest.mark.parametrize("when", ["while writing", "while swapping"])
def test_an_interrupted_test_leaves_the_earlier_evaluation_as_it_was(pairs, tmp_path, monkeypatch, when):
    import egoflow.evaluation.suite as suite

    out = tmp_path / "report"
    assert runner.invoke(app, ["test", "--baseline", "zero", "--data", str(pairs), "--points", "64",
                               "--out", str(out)]).exit_code == 0
    (out / "notes.txt").write_text("mine")
    before = _snapshot(out)

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    if when == "while writing":  # the reports are staged, the figures not yet
        monkeypatch.setattr(suite, "plot_error_histogram", interrupt)
    else:  # the earlier entries are set aside one by one: Ctrl-C after the first
        real, calls = os.replace, []

        def replace_then_interrupt(src, dst):
            if Path(dst).parent.name.startswith(".egoflow-test-old-"):
                calls.append(src)
                if len(calls) == 2:
                    raise KeyboardInterrupt
            return real(src, dst)

        monkeypatch.setattr(os, "replace", replace_then_interrupt)
    result = runner.invoke(app, ["test", "--baseline", "zero", "--data", str(pairs), "--points", "32",
                                 "--seed", "1", "--out", str(out)])
    monkeypatch.undo()
    assert result.exit_code != 0
    assert when == "while writing" or len(calls) == 2
    assert _snapshot(out) == before
