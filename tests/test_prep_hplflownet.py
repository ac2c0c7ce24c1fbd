"""`egoflow prep hplflownet` on small trees in the published layouts of both datasets."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.hplflownet.convert import HplOptions, convert_hplflownet, FT3D_CAMERA
from egoflow.data_prep.hplflownet.layout import pair_folders
from egoflow.data_prep.hplflownet.read import CloudBuffers, flyingthings_record
from egoflow.data_prep.io.calib import write_calib_cam_to_cam
from egoflow.data_prep.store.check import check_store
from egoflow.data_prep.store.reader import PairStore

runner = CliRunner()


def _rotation(angle: float, axis: int) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [a for a in range(3) if a != axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def _stored_motion(seed: int) -> np.ndarray:
    """A rigid motion in the stored (Blender) frame: a turn about y (up) and a step along -z (forward)."""
    rng = np.random.default_rng(seed)
    rt = np.eye(4)
    rt[:3, :3] = _rotation(rng.uniform(-0.05, 0.05), 1) @ _rotation(rng.uniform(-0.01, 0.01), 0)
    rt[:3, 3] = [rng.uniform(-0.2, 0.2), rng.uniform(-0.05, 0.05), -rng.uniform(0.3, 0.8)]
    return rt


def _ft3d_tree(root, counts=(3, 2), points=400, with_pose=True):
    """FlyingThings3D_subset_processed_35m: x right, y up, z backward in [-35, 0); pc2 = Rt·pc1 for the
    static points, the first 40 points move on their own."""
    motions = {}
    for split, count in zip(("train", "val"), counts):
        for i in range(count):
            rng = np.random.default_rng(100 * (split == "val") + i)
            folder = root / split / f"{i:07d}"
            folder.mkdir(parents=True)
            pc1 = np.column_stack([rng.uniform(-10, 10, points), rng.uniform(-3, 5, points),
                                   rng.uniform(-34, -2, points)])
            rt = _stored_motion(100 * (split == "val") + i)
            pc2 = pc1 @ rt[:3, :3].T + rt[:3, 3]
            pc2[:40] += rng.normal(0, 0.3, (40, 3))
            np.save(folder / "pc1.npy", pc1.astype(np.float32))
            np.save(folder / "pc2.npy", pc2.astype(np.float32))
            if with_pose:
                np.save(folder / "Rt_rel.npy", rt.astype(np.float32))
            motions[(split, folder.name)] = (pc1.astype(np.float32), pc2.astype(np.float32))
    return motions


# Rows of a KITTI scene (HPL frame): (y1, y2, z1, z2) and whether the published rules keep them.
KITTI_ROWS = [
    ((-1.5, -1.5, 10.0, 10.0), "ground"),    # below -1.4 m in both clouds
    ((-1.5, -1.3, 10.0, 10.0), "keep"),      # below in pc1 only
    ((-1.3, -1.5, 10.0, 10.0), "keep"),      # below in pc2 only
    ((-1.4, -1.4, 10.0, 10.0), "keep"),      # at the threshold: not below
    ((0.5, 0.5, 34.9, 34.9), "keep"),
    ((0.5, 0.5, 35.0, 20.0), "far"),         # depth 35 in pc1
    ((0.5, 0.5, 20.0, 35.5), "far"),         # beyond in pc2
    ((-2.0, -2.0, 36.0, 36.0), "far ground"),
]


def _kitti_tree(root, scenes=range(10)):
    for index in scenes:
        folder = root / f"{index:06d}"
        folder.mkdir(parents=True)
        rows = np.array([r for r, _ in KITTI_ROWS] * 3, dtype=np.float32)
        x = np.arange(len(rows), dtype=np.float32) * 0.1 + index
        pc1 = np.column_stack([x, rows[:, 0], rows[:, 2]]).astype(np.float32)
        pc2 = np.column_stack([x + 0.05, rows[:, 1], rows[:, 3]]).astype(np.float32)
        np.save(folder / "pc1.npy", pc1)
        np.save(folder / "pc2.npy", pc2)


def _labels() -> list[str]:
    return [label for _, label in KITTI_ROWS] * 3


def _prep(*args):
    return runner.invoke(app, ["prep", "hplflownet", *map(str, args)])


def _error_line(result) -> str:
    assert result.exit_code != 0, result.output
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.output
    return errors[0]


def test_flyingthings_import_flips_into_hpl_and_conjugates_the_pose(tmp_path):
    motions = _ft3d_tree(tmp_path / "ft3d")
    out = tmp_path / "out"
    result = _prep(tmp_path / "ft3d", "--dataset", "flyingthings3d", "--out", out)
    assert result.exit_code == 0, result.output
    assert "3 of the full set's 19640 folders found (a partial copy)" in result.output
    assert "2 of the full set's 3824 folders found" in result.output
    for split, count in (("train", 3), ("val", 2)):
        assert check_store(out / f"{split}.h5").ok
        with PairStore(out / f"{split}.h5") as store:
            assert store.ids == [f"{i:07d}" for i in range(count)] and store.attrs["dataset"] == "flyingthings3d"
            for pair_id in store.ids:
                rec = store[pair_id]
                pc1, pc2 = motions[(split, pair_id)]
                assert rec.source == f"{split}/{pair_id}"
                # HPL = (-x, y, -z) of the stored frame, the same points in the same order
                np.testing.assert_array_equal(rec.pc1, pc1 * np.float32([-1, 1, -1]))
                np.testing.assert_allclose(rec.pc1 + rec.flow, pc2 * np.float32([-1, 1, -1]), atol=1e-5)
                # the stored pose moves the static HPL points of pc1 onto pc2, not the 40 movers
                moved = rec.pc1 @ rec.pose[:3, :3].T + rec.pose[:3, 3]
                residual = np.linalg.norm(moved - (rec.pc1 + rec.flow), axis=1)
                assert residual[40:].max() < 1e-4 and np.median(residual[:40]) > 0.1
                assert rec.proj[0, 0] == 1050.0 and rec.image_size == (540, 960)



@pytest.mark.parametrize("order", ["C", "F"])
def test_flyingthings_record_is_exact_over_several_blocks_and_either_memory_order(tmp_path, order):
    motions = _ft3d_tree(tmp_path / "ft3d", counts=(1, 0), points=20_001)  # 2 whole blocks + a partial one
    pc1, pc2 = motions[("train", "0000000")]
    pc1[0, 0] = -0.0  # a flip toggles the sign bit of zeros too
    folder = pair_folders(tmp_path / "ft3d", "flyingthings3d", "train")[0]
    np.save(folder.pc1, np.asarray(pc1, order=order))
    np.save(folder.pc2, np.asarray(pc2, order=order))
    rec = flyingthings_record(folder, FT3D_CAMERA)
    signs = np.float32([-1, 1, -1])
    assert rec.pc1.tobytes() == (pc1 * signs).tobytes()
    assert rec.flow.tobytes() == ((pc2 - pc1) * signs).tobytes()


def test_pooled_buffers_are_reused_for_the_next_pairs_and_give_exact_values(tmp_path):
    root = tmp_path / "ft3d"
    sizes = (1000, 900, 2000)  # smaller: the first pair's buffer serves; larger than its headroom: a new one
    clouds = {}
    for i, points in enumerate(sizes):
        motions = _ft3d_tree(tmp_path / f"t{i}", counts=(1, 0), points=points)
        (root / "train").mkdir(parents=True, exist_ok=True)
        (tmp_path / f"t{i}" / "train" / "0000000").rename(root / "train" / f"{i:07d}")
        clouds[i] = motions[("train", "0000000")]
    folders = pair_folders(root, "flyingthings3d", "train")
    buffers, signs = CloudBuffers(), np.float32([-1, 1, -1])
    lent = []
    for i, folder in enumerate(folders):
        rec = flyingthings_record(folder, FT3D_CAMERA, buffers)
        pc1, pc2 = clouds[i]
        assert rec.pc1.tobytes() == (pc1 * signs).tobytes()
        assert rec.flow.tobytes() == ((pc2 - pc1) * signs).tobytes()
        reused = any(np.shares_memory(rec.pc1, old) for old in lent)
        assert reused == (i == 1), i
        lent = [rec.pc1, rec.flow]
        buffers.give_back(rec.pc1, rec.flow)

def test_flyingthings_without_rt_rel_writes_no_pose_and_limit_takes_the_first(tmp_path):
    _ft3d_tree(tmp_path / "ft3d", with_pose=False)
    out = tmp_path / "out"
    result = _prep(tmp_path / "ft3d", "--dataset", "flyingthings3d", "--out", out, "--limit", "2", "--workers", "0")
    assert result.exit_code == 0, result.output
    with PairStore(out / "train.h5") as store:
        assert store.ids == ["0000000", "0000001"]
        assert all(store[i].pose is None for i in store.ids)


def test_kitti_mapping_ground_and_depth_rules_are_exact(tmp_path):
    _kitti_tree(tmp_path / "kitti")
    out = tmp_path / "out"
    result = _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", out)
    assert result.exit_code == 0, result.output
    assert "10 of the full set's 200 folders found" in result.output
    keep = np.array([label == "keep" for label in _labels()])
    with PairStore(out / "training.h5") as store:
        # scenes 0, 1, 4, 5, 6 have no KITTI raw data (empty lines of the devkit mapping)
        assert store.ids == ["000002", "000003", "000007", "000008", "000009"]
        rec = store["000003"]
        pc1 = np.load(tmp_path / "kitti" / "000003" / "pc1.npy")
        pc2 = np.load(tmp_path / "kitti" / "000003" / "pc2.npy")
        np.testing.assert_array_equal(rec.pc1, pc1[keep])  # already in the HPL frame: no flip
        np.testing.assert_allclose(rec.pc1 + rec.flow, pc2[keep], atol=1e-6)
        assert rec.proj is None and rec.image_size is None and rec.masks == {}
    assert check_store(out / "training.h5").ok

    marked = tmp_path / "marked"
    result = _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", marked, "--keep-ground", "--all-scenes")
    assert result.exit_code == 0, result.output
    near = np.array([label in ("keep", "ground") for label in _labels()])
    with PairStore(marked / "training.h5") as store:
        assert len(store) == 10
        rec = store["000000"]
        assert len(rec.pc1) == near.sum()
        np.testing.assert_array_equal(rec.masks["ground"], np.array(_labels())[near] == "ground")


def test_kitti_calib_gives_each_scene_its_p_rect_02(tmp_path):
    _kitti_tree(tmp_path / "kitti", scenes=[2, 3])
    calib = tmp_path / "calib_cam_to_cam"
    for index, focal in ((2, 721.5377), (3, 707.0493)):
        proj = np.array([[focal, 0, 609.5, 44.8], [0, focal, 172.8, 0.2], [0, 0, 1, 0.0027]])
        write_calib_cam_to_cam(calib / f"{index:06d}.txt", {"S_rect_02": np.array([1242.0, 375.0]),
                                                          "P_rect_02": proj})
    out = tmp_path / "out"
    result = _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", out, "--calib", calib)
    assert result.exit_code == 0, result.output
    with PairStore(out / "training.h5") as store:
        assert store["000002"].proj[0, 0] == pytest.approx(721.5377)
        assert store["000003"].proj[0, 0] == pytest.approx(707.0493)
        assert store["000003"].proj[2, 3] == pytest.approx(0.0027) and store["000003"].image_size == (375, 1242)

    (calib / "000003.txt").unlink()
    missing = _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", tmp_path / "again", "--calib", calib)
    assert "000003.txt: file not found" in _error_line(missing)


def _corrupt(folder, kind):
    pc1 = np.load(folder / "pc1.npy")
    if kind == "missing pc2":
        (folder / "pc2.npy").unlink()
    elif kind == "length":
        np.save(folder / "pc2.npy", pc1[:-1])
    elif kind == "dtype":
        np.save(folder / "pc2.npy", pc1.astype(np.float64))
    elif kind == "shape":
        np.save(folder / "pc2.npy", np.column_stack([pc1, pc1[:, :1]]))
    elif kind == "non-finite":
        pc1[5, 1] = np.nan
        np.save(folder / "pc1.npy", pc1)
    elif kind == "non-finite pc2":
        pc2 = np.load(folder / "pc2.npy")
        pc2[7, 2] = np.inf
        np.save(folder / "pc2.npy", pc2)
    elif kind == "overflow":  # both clouds finite, their difference is not
        pc1[3, 0], pc2 = 3e38, pc1.copy()
        pc2[3, 0] = -3e38
        np.save(folder / "pc1.npy", pc1)
        np.save(folder / "pc2.npy", pc2)
    elif kind == "non-rigid":
        rt = np.load(folder / "Rt_rel.npy")
        rt[:3, :3] *= 1.01
        np.save(folder / "Rt_rel.npy", rt)
    elif kind == "truncated":
        data = (folder / "pc1.npy").read_bytes()
        (folder / "pc1.npy").write_bytes(data[:-10])
    elif kind == "unreadable":
        (folder / "pc1.npy").write_bytes(b"\x93NUMPY garbage")


@pytest.mark.parametrize("kind,file,words", [
    ("missing pc2", "pc2.npy", "file not found"), ("length", "pc2.npy", "index-aligned"),
    ("dtype", "pc2.npy", "float64, expected float32"), ("shape", "pc2.npy", "expected (N, 3)"),
    ("non-finite", "pc1.npy", "non-finite"), ("non-finite pc2", "pc2.npy", "1 row(s) with non-finite"),
    ("overflow", "pc2.npy", "pc2 − pc1 overflows float32 in 1 row(s)"), ("non-rigid", "Rt_rel.npy", "not a rigid motion"),
    ("unreadable", "pc1.npy", "not a readable .npy"), ("truncated", "pc1.npy", "truncated"),
])
def test_bad_input_stops_with_one_line_and_no_output(tmp_path, kind, file, words):
    _ft3d_tree(tmp_path / "ft3d", counts=(2, 2), points=60)
    folder = tmp_path / "ft3d" / "val" / "0000001"  # the last pair read: train.h5 was already written
    _corrupt(folder, kind)
    out = tmp_path / "out"
    result = _prep(tmp_path / "ft3d", "--dataset", "flyingthings3d", "--out", out)
    line = _error_line(result)
    assert str(folder / file) in line and words in line, line
    assert not out.exists() or not any(out.iterdir())

    skipped = _prep(tmp_path / "ft3d", "--dataset", "flyingthings3d", "--out", out, "--skip-bad")
    assert skipped.exit_code == 0, skipped.output
    assert "skipped (bad input):" in skipped.output and str(folder / file) in skipped.output.replace("\n", "")
    with PairStore(out / "val.h5") as store:
        assert store.ids == ["0000000"]


def test_a_rerun_resumes_and_keeps_the_pairs(tmp_path):
    _kitti_tree(tmp_path / "kitti", scenes=[2, 3, 7])
    out = tmp_path / "out"
    assert _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", out, "--limit", "1").exit_code == 0
    rest = _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", out)  # goes on past the earlier --limit
    assert rest.exit_code == 0 and "2 pairs written, 1 already there" in rest.output
    again = _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", out)
    assert again.exit_code == 0 and "0 pairs written, 3 already there" in again.output
    other = _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", out, "--keep-ground")
    assert "overwrite" in _error_line(other)
    (tmp_path / "a_file").write_text("")
    refused = _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", tmp_path / "a_file")  # Typer's own check
    assert refused.exit_code == 2 and "is a file" in refused.output
    with pytest.raises(DataFormatError, match="not a folder"):
        convert_hplflownet(HplOptions(tmp_path / "kitti", "kitti", tmp_path / "a_file"), created_by="test")
    with PairStore(out / "training.h5") as store:
        assert store.ids == ["000002", "000003", "000007"] and store["000002"].masks == {}


def test_prep_hplflownet_imports_no_torch(tmp_path):
    import subprocess
    import sys

    _kitti_tree(tmp_path / "kitti", scenes=[2])
    code = ("import sys; from egoflow.cli.commands import prep_hplflownet; "
            "from egoflow.data_prep.hplflownet.convert import convert_hplflownet; print('torch' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


def test_egoflow_test_skips_the_2d_metrics_of_pairs_without_a_camera(tmp_path, tiny_checkpoint):
    import json

    _kitti_tree(tmp_path / "kitti", scenes=[2, 3])
    _prep(tmp_path / "kitti", "--dataset", "kitti", "--out", tmp_path / "out")
    checkpoint = tiny_checkpoint(tmp_path / "tiny.ckpt")
    result = runner.invoke(app, ["test", str(checkpoint), "--data", str(tmp_path / "out" / "training.h5"),
                                 "--out", str(tmp_path / "test")])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "2 of 2 pairs store no camera projection" in text and "EPE2D and Acc2D are left out" in text
    metrics = json.loads((tmp_path / "test" / "metrics.json").read_text())["metrics"]
    assert "EPE3D" in metrics and "EPE2D" not in metrics and "Acc2D" not in metrics
