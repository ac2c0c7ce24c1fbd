"""What a refused, failed or interrupted command leaves: the earlier output whole (every file of a prep set
together, a run folder's every entry), never a mix of two data sets, nothing changed by a refusal, and no
folder deleted that this process did not make."""

from __future__ import annotations

import builtins
import io
import os
import signal
import shutil
from pathlib import Path

import lightning.pytorch  # noqa: F401  (binds its log handler to this process's stderr; see test_bad_input)
import numpy as np
import pytest
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.store.reader import PairStore
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter, file_attributes
from egoflow.data_prep.store.output_set import OutputInterrupted, OutputSet
from egoflow.data_prep.synthetic.pairs import write_synthetic_pairs
from egoflow.training.run_folder import RunFolder

runner = CliRunner()
pytestmark = pytest.mark.usefixtures("one_thread")

SYNTHETIC = ["prep", "synthetic", "--pairs", "3", "--points", "200", "--val-fraction", "0.34"]
FIT = ["fit", "--model", "tiny", "--mode", "full", "--points", "64", "--batch-size", "2", "--workers", "0",
       "--stride", "1", "--iters", "1", "--accelerator", "cpu", "--devices", "1"]


def _snapshot(folder: Path) -> dict:
    """Every entry under ``folder``: a file's bytes and mtime, a folder's presence."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns) if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def _error_line(result) -> str:
    assert "Traceback" not in result.output, result.output
    errors = [line for line in result.output.splitlines() if line.lower().startswith("error:")]
    assert len(errors) == 1, result.output
    return " ".join(errors[0].split())


def _hpl_root(root: Path, pairs: int = 3, seed: int = 0) -> Path:
    """A tiny HPLFlowNet-processed FlyingThings3D folder (train/ and val/); ``seed`` makes another data set."""
    rng = np.random.default_rng(seed)
    for split in ("train", "val"):
        for i in range(pairs):
            folder = root / split / f"{i:07d}"
            folder.mkdir(parents=True)
            cloud = rng.uniform(-10, -1, (50, 3)).astype(np.float32)
            np.save(folder / "pc1.npy", cloud)
            np.save(folder / "pc2.npy", cloud + np.float32(0.1))
    return root


def _hpl(root: Path, out: Path, *extra: str) -> list[str]:
    return ["prep", "hplflownet", str(root), "--dataset", "flyingthings3d", "--out", str(out), "--workers", "0",
            *extra]


def _interrupt_in(monkeypatch, name: str, after: int = 0) -> None:
    """Ctrl-C when the writer of the file ``name`` is about to write its pair number ``after``."""
    write = PairWriter.write
    count = {"n": 0}

    def interrupted(self, record):
        if self.path.name == name:
            if count["n"] == after:
                raise KeyboardInterrupt
            count["n"] += 1
        return write(self, record)

    monkeypatch.setattr(PairWriter, "write", interrupted)


def _source(path: Path) -> list[str]:
    with PairStore(path) as store:
        return [store[pid].source for pid in store.ids]


def _first_cloud(path: Path) -> np.ndarray:
    with PairStore(path) as store:
        return store[store.ids[0]].pc1


# --- prep: an interrupted --overwrite restores the whole set -----------------------------------------

@pytest.fixture(params=["synthetic", "hplflownet"])
def finished_set(request, tmp_path):
    """A finished train.h5 + val.h5, and the arguments of a rerun that makes another data set into it."""
    out = tmp_path / "out"
    if request.param == "synthetic":
        first, other = SYNTHETIC + [str(out)], SYNTHETIC + [str(out), "--seed", "1"]
    else:
        first, other = _hpl(_hpl_root(tmp_path / "a"), out), _hpl(_hpl_root(tmp_path / "b", seed=1), out)
    assert runner.invoke(app, first).exit_code == 0
    return out, other


@pytest.mark.parametrize("split, after", [("val.h5", 0), ("train.h5", 1)])
def test_interrupted_overwrite_puts_the_earlier_set_back_whole(finished_set, monkeypatch, split, after):
    out, other = finished_set
    before = _snapshot(out)
    _interrupt_in(monkeypatch, split, after)
    result = runner.invoke(app, other + ["--overwrite"])
    assert result.exit_code == 130, result.output
    line = _error_line(result)
    assert "interrupted" in line and "the earlier train.h5, val.h5" in line and "were put back" in line
    assert _snapshot(out) == before  # no new train.h5 beside the old val.h5, no .partial, no set-aside folder
    for name in ("train.h5", "val.h5"):
        assert runner.invoke(app, ["prep", "check", str(out / name)]).exit_code == 0


def test_overwrite_then_replaces_the_whole_set(finished_set):
    out, other = finished_set
    old = {name: _first_cloud(out / name) for name in ("train.h5", "val.h5")}
    result = runner.invoke(app, other + ["--overwrite"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["train.h5", "val.h5"]  # the set-aside folder is gone
    for name, cloud in old.items():
        assert not np.array_equal(_first_cloud(out / name), cloud)


def test_interrupted_overwrite_of_an_empty_folder_keeps_nothing(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _interrupt_in(monkeypatch, "val.h5")
    result = runner.invoke(app, SYNTHETIC + [str(out), "--overwrite"])
    assert result.exit_code == 130 and "nothing of this run was kept" in _error_line(result)
    assert not out.exists()


def test_interrupted_resume_keeps_its_pairs_and_says_so(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _interrupt_in(monkeypatch, "val.h5")
    result = runner.invoke(app, SYNTHETIC + [str(out)])
    assert result.exit_code == 130
    assert f"kept in {out / 'val.h5.partial'}" in _error_line(result)
    assert sorted(p.name for p in out.iterdir()) == ["train.h5", "val.h5.partial"]
    monkeypatch.undo()
    assert runner.invoke(app, SYNTHETIC + [str(out)]).exit_code == 0
    assert sorted(p.name for p in out.iterdir()) == ["train.h5", "val.h5"]


# --- prep: a resume continues only the same data set -------------------------------------------------

def test_hplflownet_resume_from_another_root_is_refused(tmp_path, monkeypatch):
    a, b, out = _hpl_root(tmp_path / "a"), _hpl_root(tmp_path / "b", seed=1), tmp_path / "out"
    _interrupt_in(monkeypatch, "train.h5", after=1)
    assert runner.invoke(app, _hpl(a, out)).exit_code == 130
    monkeypatch.undo()
    before = _snapshot(out)
    result = runner.invoke(app, _hpl(b, out))
    assert result.exit_code == 1
    line = _error_line(result)
    assert line.startswith(f"error: {out / 'train.h5.partial'}: earlier run has source_root='{a.resolve()}'")
    assert f"this run '{b.resolve()}'" in line and "--overwrite" in line
    assert _snapshot(out) == before
    assert runner.invoke(app, _hpl(a, out)).exit_code == 0  # the same root continues
    assert len(_source(out / "train.h5")) == 3


def test_a_finished_set_of_another_root_holds_another_data_set(tmp_path):
    a, b, out = _hpl_root(tmp_path / "a"), _hpl_root(tmp_path / "b", seed=1), tmp_path / "out"
    assert runner.invoke(app, _hpl(a, out)).exit_code == 0
    before = _snapshot(out)
    result = runner.invoke(app, _hpl(b, out))
    assert result.exit_code == 1 and "0 pairs written" not in result.output
    line = _error_line(result)
    assert line.startswith(f"error: {out / 'train.h5'}: holds another data set (source_root=") and "--overwrite" in line
    assert _snapshot(out) == before


@pytest.mark.parametrize("change, field", [(["--seed", "1"], "seed"), (["--points", "150"], "points"),
                                           (["--val-fraction", "0.67"], "split_pairs")])
def test_synthetic_rerun_with_other_settings_is_refused(tmp_path, change, field):
    out = tmp_path / "out"
    assert runner.invoke(app, SYNTHETIC + [str(out)]).exit_code == 0
    before = _snapshot(out)
    result = runner.invoke(app, SYNTHETIC + [str(out)] + change)
    assert result.exit_code == 1
    assert f"{out / 'train.h5'}: holds another data set ({field}=" in _error_line(result)
    assert _snapshot(out) == before


def test_rerun_of_a_finished_set_changes_nothing(tmp_path):
    out = tmp_path / "out"
    assert runner.invoke(app, SYNTHETIC + [str(out)]).exit_code == 0
    before = _snapshot(out)
    for _ in range(2):
        assert runner.invoke(app, SYNTHETIC + [str(out)]).exit_code == 0
    assert _snapshot(out) == before  # bytes and times: created_by does not grow a "(resuming: …)"


# --- prep: a refused command changes nothing ---------------------------------------------------------

@pytest.mark.parametrize("both", ["val.h5", "train.h5"])
def test_a_file_beside_its_partial_is_refused_before_anything_changes(tmp_path, both):
    out = tmp_path / "out"
    assert runner.invoke(app, SYNTHETIC + [str(out)]).exit_code == 0
    shutil.copy(out / both, out / f"{both}.partial")
    before = _snapshot(out)
    for _ in range(2):
        result = runner.invoke(app, SYNTHETIC + [str(out)])
        assert result.exit_code == 1
        assert f"{out / both}: both it and {both}.partial exist" in _error_line(result)
    assert _snapshot(out) == before


def test_an_unreadable_partial_is_refused_before_anything_changes(tmp_path):
    out = tmp_path / "out"
    assert runner.invoke(app, SYNTHETIC + [str(out)]).exit_code == 0
    (out / "val.h5").unlink()
    (out / "val.h5.partial").write_bytes(b"not hdf5")  # as a hard kill can leave it
    before = _snapshot(out)
    result = runner.invoke(app, SYNTHETIC + [str(out)])
    assert result.exit_code == 1 and f"{out / 'val.h5.partial'}: cannot be read" in _error_line(result)
    assert _snapshot(out) == before


def test_stale_set_aside_folders_of_other_runs_are_kept(tmp_path):
    out = tmp_path / "out"
    assert runner.invoke(app, SYNTHETIC + [str(out)]).exit_code == 0
    stale = out / ".replaced-killed"
    stale.mkdir()
    (stale / "train.h5").write_bytes(b"a killed run's earlier file")
    for extra in (["--overwrite", "--seed", "2"], ["--seed", "2"]):
        result = runner.invoke(app, SYNTHETIC + [str(out)] + extra)
        assert result.exit_code == 0, result.output
        assert f"note: {stale}: left by an earlier run" in " ".join(result.output.split())
    assert (stale / "train.h5").read_bytes() == b"a killed run's earlier file"
    assert sorted(p.name for p in out.iterdir()) == [".replaced-killed", "train.h5", "val.h5"]


def test_output_set_bad_input_removes_only_the_files_this_run_started(tmp_path):
    out = tmp_path / "out"
    attrs = {out / f"{split}.h5": file_attributes(dataset="synthetic", split=split) for split in ("train", "val")}
    with PairWriter(out / "train.h5", dataset="synthetic", split="train", created_by="earlier"):
        pass  # an earlier run's file, interrupted (so a .partial) before its first pair
    (out / "train.h5").replace(out / "train.h5.partial")
    before = _snapshot(out)

    class BadInput(ValueError):
        pass

    with pytest.raises(BadInput), OutputSet(attrs, overwrite=False):
        (out / "val.h5.partial").write_bytes(b"this run's")
        raise BadInput
    assert _snapshot(out) == before  # the continued partial stays, the started one is gone


def test_output_set_bad_input_keeps_a_finished_file_that_took_more_pairs(tmp_path, write_pairs):
    out = tmp_path / "out"
    out.mkdir()
    write_pairs(out / "train.h5", pairs=2, points=50)
    attrs = {out / "train.h5": file_attributes(dataset="synthetic", split="train")}
    with pytest.raises(ValueError, match="bad pair"), OutputSet(attrs, overwrite=False):
        with PairWriter(out / "train.h5", dataset="synthetic", split="train", created_by="test") as writer:
            cloud = np.ones((5, 3), np.float32)
            writer.write(PairRecord("0000009", cloud, cloud, "pair 9", None, None))
            raise ValueError("bad pair")
    # the earlier pairs, and the one added, wait in the .partial for a rerun to finish
    assert sorted(p.name for p in out.iterdir()) == ["train.h5.partial"]
    with PairStore(out / "train.h5.partial") as store:
        assert sorted(store.ids) == ["0000000", "0000001", "0000009"]


def test_output_set_interrupt_raises_the_outcome(tmp_path):
    out = tmp_path / "out"
    attrs = {out / "training.h5": file_attributes(dataset="kitti", split="training")}
    with pytest.raises(OutputInterrupted, match="nothing was written"), OutputSet(attrs, overwrite=False):
        raise KeyboardInterrupt
    assert not out.exists()


# --- unwritable folders ----------------------------------------------------------------------------------

@pytest.fixture
def deny_writes(monkeypatch):
    """``deny_writes(folder)``: nothing can be created in, removed from or moved out of ``folder``, and the
    folder itself cannot be moved, as on a read-only folder. The os calls are refused, because root, who
    runs these tests in CI, passes every permission check; for any other user the folder is made read-only
    as well."""
    denied: set[Path] = set()
    restore: list[tuple[Path, int]] = []

    def blocked(*paths) -> bool:
        for path in paths:
            path = Path(os.fsdecode(path)).absolute()
            if path in denied or path.parent in denied:
                return True
        return False

    def refuse(path):
        raise PermissionError(13, "Permission denied", os.fsdecode(path))

    def guard(name, check):
        original = getattr(os, name)

        def guarded(*args, **kwargs):
            if check(*args) and "dir_fd" not in kwargs:
                refuse(args[0])
            return original(*args, **kwargs)
        monkeypatch.setattr(os, name, guarded)

    write_flags = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND
    guard("open", lambda path, flags, *rest: bool(flags & write_flags) and blocked(path))
    guard("mkdir", lambda path, *rest: blocked(path))
    guard("unlink", lambda path, *rest: blocked(path))
    guard("rmdir", lambda path, *rest: blocked(path))
    guard("replace", lambda src, dst, *rest: blocked(src, dst))
    guard("rename", lambda src, dst, *rest: blocked(src, dst))

    builtin_open = builtins.open

    def guarded_open(file, mode="r", *args, **kwargs):
        if isinstance(file, (str, bytes, os.PathLike)) and set(mode) & set("wax+") and blocked(file):
            refuse(file)
        return builtin_open(file, mode, *args, **kwargs)
    monkeypatch.setattr(builtins, "open", guarded_open)
    monkeypatch.setattr(io, "open", guarded_open)  # pathlib's

    def deny(folder: Path) -> None:
        folder = Path(folder).absolute()
        denied.add(folder)
        if os.geteuid() != 0:
            restore.append((folder, folder.stat().st_mode))
            folder.chmod(0o555)

    yield deny
    for folder, mode in restore:
        folder.chmod(mode)


def test_deny_writes_denies_what_a_read_only_folder_denies(tmp_path, deny_writes):
    (tmp_path / "kept").write_text("x")
    deny_writes(tmp_path)
    for attempt in (lambda: (tmp_path / "new").write_bytes(b""), lambda: (tmp_path / "sub").mkdir(),
                    lambda: (tmp_path / "kept").unlink(), lambda: (tmp_path / "kept").replace(tmp_path / "k2")):
        with pytest.raises(PermissionError):
            attempt()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"]


def test_prep_into_an_unwritable_folder_is_refused_before_anything_changes(tmp_path, deny_writes):
    out = tmp_path / "out"
    assert runner.invoke(app, SYNTHETIC + [str(out)]).exit_code == 0
    before = _snapshot(out)
    deny_writes(out)
    for extra in ([], ["--overwrite"]):
        result = runner.invoke(app, SYNTHETIC + [str(out), "--seed", "3"] + extra)
        assert result.exit_code == 1 and _error_line(result).startswith(f"error: {out}: cannot write there")
    for overwrite in (False, True):  # the library call, without the command line's output check
        with pytest.raises(DataFormatError, match=f"^{out}: cannot write there"):
            write_synthetic_pairs(out, pairs=3, seed=3, points=200, val_fraction=0.34, overwrite=overwrite)
    assert _snapshot(out) == before


# --- fit ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pairs(tmp_path_factory, write_pairs):
    return write_pairs(tmp_path_factory.mktemp("data") / "train.h5", pairs=4, points=300)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory, pairs):
    run = tmp_path_factory.mktemp("runs") / "run"
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "2", "--out", str(run)])
    assert result.exit_code == 0, result.output
    return run


@pytest.fixture
def run_copy(trained_run, tmp_path):
    copy = tmp_path / "existing"
    shutil.copytree(trained_run, copy)
    return copy


@pytest.mark.parametrize("flag", ["--overwrite", "--resume"])
@pytest.mark.parametrize("entry", ["checkpoints", "logs", "."])
def test_fit_into_an_unwritable_run_is_refused_before_anything_changes(pairs, run_copy, deny_writes, flag, entry):
    before = _snapshot(run_copy)
    folder = (run_copy / entry).absolute() if entry != "." else run_copy
    deny_writes(folder)
    args = ["--overwrite"] if flag == "--overwrite" else ["--resume", str(run_copy / "checkpoints" / "last.ckpt")]
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "4", "--out", str(run_copy)] + args)
    assert result.exit_code == 1, result.output
    line = _error_line(result)
    assert line.startswith(f"error: {folder}: cannot write there")
    assert "nothing was changed" in line or entry == "."  # RUN itself: the command line's output check
    assert _snapshot(run_copy) == before


def test_fit_overwrite_that_fails_while_setting_aside_puts_everything_back(run_copy, monkeypatch):
    before = _snapshot(run_copy)
    replace = os.replace

    def fails_on_logs(src, dst, *args, **kwargs):
        if Path(src).name == "logs":
            raise OSError(5, "Input/output error", str(src))
        return replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", fails_on_logs)
    folder = RunFolder(run_copy, overwrite=True)
    folder.check()
    with pytest.raises(OSError, match="Input/output error"):
        with folder:
            pass
    monkeypatch.undo()
    assert _snapshot(run_copy) == before  # config.yaml and checkpoints/ were moved, and are back


@pytest.mark.parametrize("flag", ["--overwrite", "--resume", "plain"])
def test_fit_keeps_a_set_aside_folder_it_did_not_make_and_says_so(pairs, run_copy, tmp_path, flag):
    out = tmp_path / "fresh" if flag == "plain" else run_copy  # plain: a folder that holds no run, only that
    stale = out / f".replaced-run-{os.getpid()}"  # a killed run's, whose PID this process has now
    (stale / "checkpoints").mkdir(parents=True)
    (stale / "checkpoints" / "last.ckpt").write_bytes(b"the only copy of an earlier run")
    args = {"--overwrite": ["--overwrite"], "--resume": ["--resume", str(run_copy / "checkpoints" / "last.ckpt")],
            "plain": []}[flag]
    result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "3", "--out", str(out)] + args)
    assert result.exit_code == 0, result.output
    assert (stale / "checkpoints" / "last.ckpt").read_bytes() == b"the only copy of an earlier run"
    assert [p.name for p in out.glob(".replaced-run-*")] == [stale.name]  # and nothing of this run's
    assert f"{stale}: left by an earlier run" in " ".join(result.output.split())


def test_ctrl_c_in_fit_overwrite_says_the_earlier_run_is_back(pairs, run_copy, monkeypatch):
    from egoflow.training.module import EgoFlowModule

    def interrupted(self, batch, batch_idx):
        raise KeyboardInterrupt

    monkeypatch.setattr(EgoFlowModule, "training_step", interrupted)
    before = _snapshot(run_copy)
    handler = signal.getsignal(signal.SIGINT)
    try:
        result = runner.invoke(app, FIT + ["--data", str(pairs), "--max-steps", "6", "--out", str(run_copy),
                                           "--overwrite"])
    finally:
        signal.signal(signal.SIGINT, handler)  # Lightning ignores further Ctrl-Cs while it shuts down
    assert result.exit_code == 130, result.output
    assert "the run that was in it is back in place" in _error_line(result)
    assert _snapshot(run_copy) == before


@pytest.mark.parametrize("overwrite", [False, True])
def test_run_folder_check_probes_the_run_folder_itself(run_copy, deny_writes, overwrite):
    from egoflow.training.run_folder import RunFolderError

    deny_writes(run_copy)
    resume = None if overwrite else run_copy / "checkpoints" / "last.ckpt"
    with pytest.raises(RunFolderError, match=f"^{run_copy}: cannot write there .*nothing was changed"):
        RunFolder(run_copy, resume=resume, overwrite=overwrite).check()


# --- a pair file another process is writing ------------------------------------------------------------------

@pytest.fixture
def held_for_writing():
    """``hold(path)``: another process opens the HDF5 file for writing (and takes HDF5's file lock) until the
    test ends, as a concurrent `prep` does with its `.partial`."""
    import subprocess
    import sys

    writers = []

    def hold(path: Path) -> None:
        writer = subprocess.Popen([sys.executable, "-c", "import sys, h5py\nf = h5py.File(sys.argv[1], 'a')\n"
                                   "print('open', flush=True)\nsys.stdin.read()", str(path)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        writers.append(writer)
        assert writer.stdout.readline().strip() == "open"

    yield hold
    for writer in writers:
        writer.communicate("", timeout=30)


@pytest.mark.parametrize("command", ["prep synthetic onto its .partial", "prep check"])
def test_a_pair_file_another_process_writes_is_named_as_such(tmp_path, held_for_writing, command):
    """Neither "not a readable HDF5 file" nor "pass --overwrite" (which would pull the file from under its
    writer): the line says another process has it open, and nothing changes."""
    out = tmp_path / "out"
    assert runner.invoke(app, ["prep", "synthetic", str(out), "--pairs", "4", "--points", "300"]).exit_code == 0
    held = out / "train.h5"
    if command == "prep check":
        args = ["prep", "check", str(held)]
    else:
        held = held.rename(out / "train.h5.partial")
        (out / "val.h5").unlink()
        args = ["prep", "synthetic", str(out), "--pairs", "4", "--points", "300"]
    held_for_writing(held)
    before = _snapshot(out)
    result = runner.invoke(app, args)
    assert result.exit_code == 1, result.output
    line = " ".join(result.output.split())
    assert f"{held}: is open for writing in another process (HDF5 file lock)" in line, line
    assert "--overwrite" not in line and "not a readable" not in line
    assert _snapshot(out) == before
