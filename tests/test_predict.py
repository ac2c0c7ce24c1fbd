"""`egoflow predict` and `egoflow.load_model`: input formats, frames, outputs, bad input."""

from __future__ import annotations

import pickle
import subprocess
import sys

import h5py
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.io.point_files import read_point_file
from egoflow import load_model
from egoflow.api import PredictionInputError
from egoflow.training.module import EgoFlowModule

runner = CliRunner()
pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, tiny_checkpoint):
    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt")


def _scene(n=400, seed=0):
    """pc1 in the HPL frame (in front of the camera), pc2 = pc1 moved a little."""
    rng = np.random.default_rng(seed)
    pc1 = np.column_stack([rng.uniform(-8, 8, n), rng.uniform(-1.5, 3, n), rng.uniform(2, 25, n)]).astype(np.float32)
    pc2 = (pc1 + np.float32([0.1, 0.0, 0.4]))[rng.permutation(n)][: n - 37]
    return pc1, pc2


# --- input formats -------------------------------------------------------------------------------

def test_every_input_format_round_trips(tmp_path):
    from plyfile import PlyData, PlyElement
    from pypcd4 import PointCloud

    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(50, 3)).astype(np.float32)
    extra = rng.normal(size=(50, 2)).astype(np.float32)

    np.save(tmp_path / "a.npy", xyz)
    np.save(tmp_path / "wide.npy", np.hstack([xyz, extra]).astype(np.float64))  # x, y, z first, then anything
    vertex = np.empty(50, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4")])
    for i, name in enumerate("xyz"):
        vertex[name] = xyz[:, i]
    vertex["intensity"] = extra[:, 0]
    PlyData([PlyElement.describe(vertex, "vertex")], text=True).write(str(tmp_path / "a.ply"))
    PointCloud.from_xyzi_points(np.hstack([xyz, extra[:, :1]])).save(tmp_path / "a.pcd")
    np.hstack([xyz, extra[:, :1]]).astype("<f4").tofile(tmp_path / "a.bin")  # KITTI Velodyne: x, y, z, reflectance

    for name in ("a.npy", "wide.npy", "a.ply", "a.pcd", "a.bin"):
        points = read_point_file(tmp_path / name)
        assert points.dtype == np.float32 and points.shape == (50, 3), name
        np.testing.assert_allclose(points, xyz, rtol=1e-6, atol=1e-6, err_msg=name)


def _npz_bytes() -> bytes:
    import io

    buffer = io.BytesIO()
    np.savez(buffer, points=np.zeros((5, 3), np.float32))
    return buffer.getvalue()


def test_a_small_square_or_wide_cloud_is_not_taken_for_a_transposed_one(tmp_path):
    # 3 points of x, y, z (3, 3) and 3 points with an intensity (3, 4) are clouds as they are
    for shape in [(3, 3), (4, 4), (5, 4), (60, 3)]:
        np.save(tmp_path / "c.npy", np.ones(shape, np.float32))
        assert read_point_file(tmp_path / "c.npy").shape == (shape[0], 3)


@pytest.mark.parametrize("name,write,words", [
    ("empty.npy", lambda p: np.save(p, np.zeros((0, 3), np.float32)), "holds no points"),
    ("flat.npy", lambda p: np.save(p, np.zeros(9, np.float32)), "expected (N, 3)"),
    ("two.npy", lambda p: np.save(p, np.zeros((5, 2), np.float32)), "expected (N, 3)"),
    ("nan.npy", lambda p: np.save(p, np.array([[0, 0, 0], [np.nan, 1, 1]], np.float32)), "non-finite"),
    ("junk.npy", lambda p: p.write_bytes(b"not numpy"), "not a readable .npy array: no NumPy header (the file "
                                                         "starts b'not nu')"),
    ("zero.npy", lambda p: p.write_bytes(b""), "not a readable .npy array: the file is empty"),
    ("pickle.npy", lambda p: p.write_bytes(pickle.dumps([1, 2, 3])), "no NumPy header"),
    ("odd.bin", lambda p: p.write_bytes(b"\0" * 20), "not a whole number"),
    ("junk.ply", lambda p: p.write_text("ply\nformat nonsense\n"), "not a readable PLY"),
    ("junk.pcd", lambda p: p.write_text("garbage\n"), "not a readable PCD"),
    ("cloud.xyz", lambda p: p.write_text("1 2 3\n"), "unknown point-cloud format"),
    ("rows.npy", lambda p: np.save(p, np.zeros((3, 50), np.float32)), "shape (3, 50) looks transposed"),
    ("rows4.npy", lambda p: np.save(p, np.zeros((4, 50), np.float32)), "shape (4, 50) looks transposed"),
    ("archive.npy", lambda p: p.write_bytes(_npz_bytes()), "a .npz archive (arrays: points), not a .npy array"),
    ("far.npy", lambda p: np.save(p, np.array([[0, 0, 1], [1e30, 0, 1], [1, 1, 1]], np.float32)),
     "1 row(s) with a value beyond ±1e+06"),
    ("far.bin", lambda p: np.array([[0, 0, 1, 0], [1, 1, -2e6, 0]], "<f4").tofile(p), "beyond ±1e+06"),
])
def test_bad_point_files_name_the_file(tmp_path, name, write, words):
    path = tmp_path / name
    write(path)
    with pytest.raises(DataFormatError) as err:
        read_point_file(path)
    assert str(path) in str(err.value) and words in str(err.value) and "\n" not in str(err.value)


# --- frames --------------------------------------------------------------------------------------

# The same points in each frame, by hand from the definitions: HPL (x left, y up, z forward),
# OpenCV (x right, y down, z forward), LiDAR (x forward, y left, z up).
TO_FRAME = {"opencv": lambda p: np.stack([-p[:, 0], -p[:, 1], p[:, 2]], 1),
            "lidar": lambda p: np.stack([p[:, 2], p[:, 0], p[:, 1]], 1)}


@pytest.mark.parametrize("frame", ["opencv", "lidar"])
def test_prediction_in_another_frame_is_the_hpl_prediction_converted(checkpoint, frame):
    model = load_model(checkpoint)
    pc1, pc2 = _scene()
    hpl = model.predict(pc1, pc2)
    convert = TO_FRAME[frame]
    other = model.predict(convert(pc1), convert(pc2), frame=frame)
    assert other.frame == frame and other.iters == 2
    for name in ("flow", "ego_flow", "nonrigid_flow"):
        np.testing.assert_allclose(getattr(other, name), convert(getattr(hpl, name)), atol=1e-4, err_msg=name)
    # the pose acts in the input frame: ego_flow = (R - I)·p + t there
    assert np.abs(hpl.pose[:3, 3]).max() > 1e-3  # a real motion, not the identity
    p1 = convert(pc1).astype(np.float64)
    moved = p1 @ other.pose[:3, :3].T + other.pose[:3, 3]
    np.testing.assert_allclose(moved - p1, other.ego_flow, atol=1e-4)
    np.testing.assert_allclose(other.ego_flow + other.nonrigid_flow, other.flow, atol=1e-5)


def test_numpy_and_torch_inputs_agree_and_points_all_keeps_every_row(checkpoint):
    model = load_model(checkpoint)
    pc1, pc2 = _scene(n=1237)
    a = model.predict(pc1, pc2, iters=1)
    b = model.predict(torch.from_numpy(pc1), torch.from_numpy(np.hstack([pc2, pc2[:, :1]])), iters=1)
    assert a.flow.shape == (1237, 3) and np.array_equal(a.indices, np.arange(1237)) and a.iters == 1
    np.testing.assert_array_equal(a.flow, b.flow)
    sampled = model.predict(pc1, pc2, points=500, seed=3)
    assert sampled.flow.shape == (500, 3) and len(np.unique(sampled.indices)) == 500
    assert not np.array_equal(sampled.indices, np.arange(500))


def test_total_flow_model_has_no_ego_motion(tmp_path, tiny_checkpoint):
    model = load_model(tiny_checkpoint(tmp_path / "total.ckpt", variant="total"))
    out = model.predict(*_scene(n=300))
    assert not out.decomposed and np.array_equal(out.pose, np.eye(4)) and not out.ego_flow.any()


def test_imported_checkpoint_layout_predicts_the_same(checkpoint, tmp_path):
    payload = torch.load(checkpoint, weights_only=True)
    module = EgoFlowModule(payload["hyper_parameters"]["config"])
    module.load_state_dict(payload["state_dict"])
    imported = tmp_path / "imported.ckpt"  # the layout `egoflow import-checkpoint` writes
    torch.save({"state_dict": module.model.state_dict(), "egoflow_config": module.model.config.to_dict(),
                "source": "test"}, imported)
    pc1, pc2 = _scene(n=200)
    np.testing.assert_array_equal(load_model(imported).predict(pc1, pc2).flow, load_model(checkpoint).predict(pc1, pc2).flow)


@pytest.mark.parametrize("pc1,words", [
    (np.zeros((2, 3), np.float32), "at least 3"),
    (np.zeros((5, 2), np.float32), "expected (N, 3)"),
    (np.array([[0, 0, 1], [np.inf, 0, 1], [1, 1, 1]], np.float32), "non-finite"),
    (np.zeros((3, 400), np.float32), "looks transposed"),
    (torch.zeros(3, 10), "looks transposed"),
    (np.array([[0, 0, 1], [0, 1e30, 1], [1, 1, 1]], np.float32), "beyond ±1e.06"),
])
def test_api_refuses_clouds_the_model_cannot_take(checkpoint, pc1, words):
    with pytest.raises(PredictionInputError, match=words.replace("(", r"\(").replace(")", r"\)")):
        load_model(checkpoint).predict(pc1, _scene()[1])


# --- the command ---------------------------------------------------------------------------------

def _predict(*args):
    return runner.invoke(app, ["predict", *map(str, args)])


def test_predict_writes_npz_ply_and_h5_in_the_input_frame(checkpoint, tmp_path):
    from plyfile import PlyData

    pc1, pc2 = _scene(n=400)
    lidar = TO_FRAME["lidar"]
    np.save(tmp_path / "pc1.npy", lidar(pc1))
    np.hstack([lidar(pc2), np.ones((len(pc2), 1))]).astype("<f4").tofile(tmp_path / "pc2.bin")
    expected = load_model(checkpoint).predict(lidar(pc1), lidar(pc2), frame="lidar")

    result = _predict(checkpoint, tmp_path / "pc1.npy", tmp_path / "pc2.bin", "--frame", "lidar", "--out",
                      tmp_path / "out.npz")
    assert result.exit_code == 0, result.output
    saved = np.load(tmp_path / "out.npz")
    np.testing.assert_allclose(saved["flow"], expected.flow, atol=1e-6)
    assert saved["pose"].shape == (4, 4) and int(saved["iters"]) == 2 and str(saved["frame"]) == "lidar"
    assert {"ego_flow", "nonrigid_flow", "indices"} <= set(saved.files)

    assert _predict(checkpoint, tmp_path / "pc1.npy", tmp_path / "pc2.bin", "--frame", "lidar", "--out",
                    tmp_path / "out.ply").exit_code == 0
    vertex = PlyData.read(str(tmp_path / "out.ply"))["vertex"].data
    np.testing.assert_allclose(vertex["x"], lidar(pc1)[:, 0])
    np.testing.assert_allclose(np.stack([vertex[f"flow_{a}"] for a in "xyz"], 1), expected.flow, atol=1e-6)
    fastest, slowest = np.argmax(np.linalg.norm(expected.flow, axis=1)), np.argmin(np.linalg.norm(expected.flow, axis=1))
    colours = np.stack([vertex[c] for c in ("red", "green", "blue")], 1).astype(int)
    assert not np.array_equal(colours[fastest], colours[slowest])

    assert _predict(checkpoint, tmp_path / "pc1.npy", tmp_path / "pc2.bin", "--frame", "lidar", "--points", "100",
                    "--out", tmp_path / "out.h5").exit_code == 0
    with h5py.File(tmp_path / "out.h5") as f:
        group = f["pairs/pc1"]
        assert f.attrs["frame"] == "lidar" and group["pc1"].shape == (100, 3) and group["flow_pred"].shape == (100, 3)
        assert group["pose_pred"].shape == (4, 4)


def test_predict_on_a_pair_file_writes_every_pair(checkpoint, tmp_path, write_pairs):
    data = write_pairs(tmp_path / "pairs.h5", pairs=2, points=300)
    result = _predict(checkpoint, "--data", data, "--out", tmp_path / "pred.h5")
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "pred.h5") as f:
        assert len(f["pairs"]) == 2
        for group in f["pairs"].values():
            assert group["flow_pred"].shape == group["pc1"].shape


@pytest.mark.parametrize("content,words", [
    (np.zeros((0, 3), np.float32), "holds no points"),
    (np.zeros((2, 3), np.float32), "at least 3"),
    (np.zeros((5, 2), np.float32), "expected (N, 3)"),
    (np.array([[0, 0, 1], [np.nan, 0, 1], [1, 1, 1]], np.float32), "non-finite"),
])
def test_predict_bad_input_is_one_line_naming_the_file(checkpoint, tmp_path, content, words):
    np.save(tmp_path / "bad.npy", content)
    np.save(tmp_path / "good.npy", _scene()[1])
    result = _predict(checkpoint, tmp_path / "good.npy", tmp_path / "bad.npy", "--out", tmp_path / "o.npz")
    assert result.exit_code == 1 and "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and str(tmp_path / "bad.npy") in errors[0] and words in errors[0], result.output
    assert not (tmp_path / "o.npz").exists()


def test_predict_refuses_an_unreadable_checkpoint_and_an_unknown_output(checkpoint, tmp_path):
    np.save(tmp_path / "pc.npy", _scene()[0])
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    bad = _predict(tmp_path / "junk.ckpt", tmp_path / "pc.npy", tmp_path / "pc.npy", "--out", tmp_path / "o.npz")
    assert bad.exit_code == 1 and "junk.ckpt" in bad.output and "Traceback" not in bad.output
    other = _predict(checkpoint, tmp_path / "pc.npy", tmp_path / "pc.npy", "--out", tmp_path / "o.txt")
    assert other.exit_code == 2 and ".npz, .ply or .h5" in other.output  # an option error: exit 2


def test_import_egoflow_stays_light():
    # load_model itself (imported at the top of this module) is what the other tests use
    code = "import sys, egoflow; print('torch' in sys.modules, 'load_model' in egoflow.__all__)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False", "True"]


def test_the_frame_choices_of_the_cli_are_the_apis():
    from egoflow.cli.choices import Frame
    from egoflow.api import FRAMES

    assert tuple(f.value for f in Frame) == tuple(FRAMES)


@pytest.mark.parametrize("device, words", [("bogus", "not a torch device"), ("cuda:7", "CUDA device"),
                                           ("meta", "egoflow runs on cpu, cuda or mps"),
                                           ("cpu:9", "one cpu device"), ("cpu:1", "one cpu device"),
                                           (None, "not a torch device")])
def test_load_model_refuses_a_device_this_machine_lacks_before_reading_the_checkpoint(tmp_path, device, words):
    from egoflow.devices import DeviceError

    if device == "cuda:7" and torch.cuda.device_count() > 7:
        pytest.skip("this machine has a cuda:7")
    with pytest.raises(DeviceError, match=f"'{device}': .*{words}"):  # None: the API called with device=None
        load_model(tmp_path / "never-read.ckpt", device=device)


@pytest.mark.parametrize("given, words", [
    (None, "checkpoint None: expected a file path or pretrained:NAME, not a NoneType"),
    (3.5, "expected a file path or pretrained:NAME, not a float"),
    ("{tmp}", "{tmp}: is a folder, not a file"),
    ("/dev/null", "/dev/null: not a regular file"),
    ("{tmp}/missing.ckpt", "missing.ckpt: no such checkpoint file"),
    ("pretrained:nosuch", "pretrained:nosuch: no such shipped model"),
])
def test_load_model_of_no_checkpoint_file_is_an_egoflow_error(tmp_path, given, words):
    from egoflow.base.errors import EgoflowError

    given = given.format(tmp=tmp_path) if isinstance(given, str) else given
    with pytest.raises(EgoflowError) as info:
        load_model(given)
    assert words.format(tmp=tmp_path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("options, words", [
    ({"points": 10.5}, "points=10.5: expected a whole number"), ({"points": "most"}, "points='most'"),
    ({"points": True}, "points=True"), ({"points": 2}, "points=2: expected a whole number of 3 or more"),
    ({"iters": 2.5}, "iters=2.5: expected a whole number"), ({"iters": -1}, "from 0 to 100"),
    ({"iters": 10 ** 8}, "iters=100000000: expected a whole number from 0 to 100"),
    ({"seed": "x"}, "seed='x': expected a whole number"), ({"seed": 2 ** 70}, "seed=1180591620717411303424: expected"),
    ({"seed": -1}, "seed=-1: expected a whole number from 0 to 4294967295"),
])
def test_api_predict_refuses_counts_that_are_no_whole_number_in_range(checkpoint, options, words):
    pc1, pc2 = _scene(n=50)
    with pytest.raises(PredictionInputError, match=words.replace("(", r"\(")):
        load_model(checkpoint).predict(pc1, pc2, **options)


def test_api_predict_points_all_and_numpy_integers(checkpoint):
    pc1, pc2 = _scene(n=50)
    model = load_model(checkpoint)
    every = model.predict(pc1, pc2, points="all")
    np.testing.assert_array_equal(every.flow, model.predict(pc1, pc2).flow)
    assert len(every.flow) == 50 and len(model.predict(pc1, pc2, points=np.int64(20), iters=np.int32(1)).flow) == 20


def test_the_iters_bound_in_the_help_is_max_iters():
    from egoflow.models.config import MAX_ITERS

    for command in ("predict", "test"):
        assert f"to {MAX_ITERS}" in " ".join(runner.invoke(app, [command, "--help"]).output.split())
