"""`egoflow prep check` on a good file (exit 0) and on files broken one way each (non-zero, problem named)."""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter, partial_path

runner = CliRunner()


def write_good(path, pairs: int = 3) -> None:
    """Pairs with poses rotating 10°, 20°, … about y and moving 0.5, 1.0, … forward, plus a static mask."""
    rng = np.random.default_rng(7)
    with PairWriter(path, dataset="kitti", split="training", created_by="egoflow 0.1.0 pytest") as writer:
        for i in range(pairs):
            n = 100 * (i + 1)
            a = np.radians(10.0 * (i + 1))
            pose = np.eye(4)
            pose[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
            pose[2, 3] = 0.5 * (i + 1)
            writer.write(PairRecord(f"{i:06d}", rng.normal(size=(n, 3)).astype(np.float32),
                                    rng.normal(size=(n, 3)).astype(np.float32), f"{i:06d}",
                                    np.hstack([np.eye(3), np.zeros((3, 1))]), (375, 1242), pose=pose,
                                    masks={"static": rng.random(n) < 0.5}))


def check(path):
    return runner.invoke(app, ["prep", "check", str(path)])


def test_good_file_passes_with_summary(tmp_path):
    path = tmp_path / "training.h5"
    write_good(path)
    result = check(path)
    assert result.exit_code == 0, result.output
    assert "3 pairs, no problems" in result.output
    assert "100 / 200 / 300" in result.output          # points per pair min / median / max
    assert "10.000 / 20.000 / 30.000" in result.output  # rotation angles, degrees
    assert "0.500 / 1.000 / 1.500" in result.output     # translation lengths


def _replace(group, name, data):
    del group[name]
    group[name] = data


def _shear_rotation(f):
    pose = f["pairs/000001/pose"][()]
    pose[:3, :3] = pose[:3, :3] @ [[1, 1e-3, 0], [0, 1, 0], [0, 0, 1]]  # det stays 1
    _replace(f["pairs/000001"], "pose", pose)


def _reflect_rotation(f):
    pose = f["pairs/000001/pose"][()]
    pose[:3, 1] *= -1
    _replace(f["pairs/000001"], "pose", pose)


def _nan_flow(f):
    flow = f["pairs/000002/flow"][()]
    flow[17] = np.nan
    _replace(f["pairs/000002"], "flow", flow)


def _float64_pc1(f):
    _replace(f["pairs/000000"], "pc1", f["pairs/000000/pc1"][()].astype(np.float64))


def _drop_flow(f):
    del f["pairs/000001/flow"]


def _drop_proj(f):
    del f["pairs/000001"].attrs["proj"]


def _short_mask(f):
    _replace(f["pairs/000002"], "static", np.ones(299, bool))


def _wrong_schema(f):
    f.attrs["schema"] = "someone.else"


def _wrong_version(f):
    f.attrs["schema_version"] = 2


def _no_frame(f):
    del f.attrs["frame"]


BROKEN = [
    (_shear_rotation, "pair 000001: pose rotation is not orthonormal"),
    (_reflect_rotation, "pair 000001: pose rotation has det -1"),
    (_nan_flow, "pair 000002: flow has 1 non-finite row(s)"),
    (_float64_pc1, "pair 000000: pc1 has dtype float64, expected float32"),
    (_drop_flow, "pair 000001: dataset 'flow' is missing"),
    (_drop_proj, "pair 000001: attribute 'proj' is missing"),
    (_short_mask, "pair 000002: mask 'static' has shape (299,), expected (300,)"),
    (_wrong_schema, "file attribute 'schema' is 'someone.else', expected 'egoflow.pairs'"),
    (_wrong_version, "file attribute 'schema_version' is 2, expected 1"),
    (_no_frame, "file attribute 'frame' is missing"),
]


@pytest.mark.parametrize("breakage, problem", BROKEN, ids=[b.__name__.strip("_") for b, _ in BROKEN])
def test_broken_file_fails_naming_the_problem(tmp_path, breakage, problem):
    path = tmp_path / "training.h5"
    write_good(path)
    with h5py.File(path, "a") as f:
        breakage(f)
    result = check(path)
    assert result.exit_code == 1
    assert problem in result.output
    assert "1 problem(s) found" in result.output and "Traceback" not in result.output


def test_partial_file_reports_half_written_pairs(tmp_path):
    path = tmp_path / "training.h5"
    write_good(path)
    with h5py.File(path, "a") as f:
        f.create_dataset("incomplete/000009/pc1", data=np.zeros((3, 3), np.float32))
    result = check(path)
    assert result.exit_code == 1 and "half-written pairs" in result.output


def test_unreadable_file_is_a_one_line_error(tmp_path):
    path = tmp_path / "training.h5"
    path.write_text("plain text")
    result = check(path)
    assert result.exit_code == 1
    assert "not a readable HDF5 file" in result.output and str(path) in result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize("kind, words", [("missing", "no such file"), ("folder", "is a folder, not an HDF5 file"),
                                         ("device", "not a regular file"), ("fifo", "not a regular file")])
def test_a_path_that_is_no_file_is_refused_before_any_work(tmp_path, kind, words):
    path = {"missing": tmp_path / "training.h5", "folder": tmp_path, "device": Path("/dev/null"),
            "fifo": tmp_path / "pipe.h5"}[kind]
    if kind == "fifo":
        os.mkfifo(path)  # opening it to read would wait for a writer forever
    result = check(path)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert f"Invalid value for 'FILE': {path}: {words}" in result.output


def test_interrupted_writer_file_is_not_mistaken_for_a_finished_one(tmp_path):
    path = tmp_path / "training.h5"
    with pytest.raises(RuntimeError):
        with PairWriter(path, dataset="kitti", split="training", created_by="t"):
            raise RuntimeError("interrupted")
    assert check(path).exit_code == 2                  # no final file
    assert check(partial_path(path)).exit_code == 1    # the partial one has no pairs


def test_static_share_quantiles_are_printed_when_a_static_mask_is_present(tmp_path):
    path = tmp_path / "synthetic.h5"
    with PairWriter(path, dataset="synthetic", split="train", created_by="pytest") as writer:
        for i, static_points in enumerate((0, 1, 2, 3, 4)):  # shares 0, 0.25, 0.5, 0.75, 1
            pc1 = np.zeros((4, 3), np.float32) + i
            writer.write(PairRecord(f"{i:06d}", pc1, np.zeros_like(pc1), f"{i:06d}",
                                    np.hstack([np.eye(3), np.zeros((3, 1))]), (90, 160), pose=np.eye(4),
                                    masks={"static": np.arange(4) < static_points}))
    result = check(path)
    assert result.exit_code == 0, result.output
    # 10% and 90% interpolate between the two lowest / highest shares.
    assert "0.00 / 0.10 / 0.50 / 0.90 / 1.00" in result.output

    bare = tmp_path / "no_mask.h5"
    with PairWriter(bare, dataset="synthetic", split="train", created_by="pytest") as writer:
        writer.write(PairRecord("000000", np.zeros((4, 3), np.float32), np.zeros((4, 3), np.float32), "0",
                                np.hstack([np.eye(3), np.zeros((3, 1))]), (90, 160)))
    result = check(bare)
    assert result.exit_code == 0, result.output
    assert "static share" not in result.output
