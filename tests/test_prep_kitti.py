"""`egoflow prep kitti`: selection, back-projection, ego-motion, ground rules, bad input, resume.

The end-to-end tests run on the synthetic KITTI tree (egoflow.data_prep.synthetic, docs/DATA_SPEC.md §D3): 3 scenes
of 320×96 with the real focal length, a known ego-motion and a car moving on its own.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import roma
import torch
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.kitti import ground
from egoflow.data_prep.kitti.backproject import RectifiedCamera, scene_points
from egoflow.data_prep.kitti.convert import GroundRule, KittiOptions, convert_kitti
from egoflow.data_prep.kitti.rigid_fit import kabsch, robust_rigid_fit
from egoflow.data_prep.kitti.scenes import KEPT_SCENES, NUM_TRAINING_SCENES
from egoflow.data_prep.kitti.selection import select_scenes
from egoflow.data_prep.rigid import rotation_angle_deg
from egoflow.data_prep.store.check import check_store
from egoflow.data_prep.synthetic.kitti_tree import render_kitti_tree

runner = CliRunner()
P_RECT_02 = np.array([[721.5377, 0.0, 609.5593, 44.85728],
                      [0.0, 721.5377, 172.854, 0.2163791],
                      [0.0, 0.0, 1.0, 0.002745884]])  # the most common KITTI matrix (docs/DATA_SPEC.md §C3)
CAM0_OFFSET_HPL = np.array([0.06, 0.0, 0.0])  # back-projected frame − camera-2 frame, HPL axes


def rotation_error_deg(r1: np.ndarray, r2: np.ndarray) -> float:
    return rotation_angle_deg(r1.T @ r2)


def random_pose(rng: np.random.Generator, degrees: float, metres: float) -> tuple[np.ndarray, np.ndarray]:
    axis = rng.normal(size=3)
    rotvec = torch.from_numpy(axis / np.linalg.norm(axis) * np.radians(degrees))
    return roma.rotvec_to_rotmat(rotvec).numpy(), rng.normal(size=3) * metres


# --- scene list ---------------------------------------------------------------------------------

def test_shipped_scene_list_is_the_142_scenes_with_raw_data():
    assert len(KEPT_SCENES) == 142 and len(set(KEPT_SCENES)) == 142
    assert list(KEPT_SCENES) == sorted(KEPT_SCENES)
    assert KEPT_SCENES[0] >= 0 and KEPT_SCENES[-1] < NUM_TRAINING_SCENES
    # devkit facts: lines 0 and 1 are empty; line 10 is the readme's example, line 199 the last drive.
    assert 0 not in KEPT_SCENES and 1 not in KEPT_SCENES
    assert 10 in KEPT_SCENES and 199 in KEPT_SCENES


def test_selection_from_a_mapping_file(tmp_path):
    mapping = tmp_path / "train_mapping.txt"
    mapping.write_text("\n2011_09_26 2011_09_26_drive_0001_sync 0000000001\n\n"
                       "2011_09_26 2011_09_26_drive_0002_sync 0000000002\n")
    assert select_scenes([0, 1, 2, 3], mapping).selected == (1, 3)
    assert select_scenes([0, 1, 2, 3], None, all_scenes=True).selected == (0, 1, 2, 3)
    assert select_scenes(list(range(200)), None).selected == KEPT_SCENES
    with pytest.raises(DataFormatError, match="4 lines, but scene 000004"):
        select_scenes([0, 4], mapping)


# --- back-projection ----------------------------------------------------------------------------

def reference_backprojection(u, v, disparity, proj, baseline):
    """Plain per-pixel inverse of P: solve P[:, :3]·X = w·[u, v, 1] − P[:, 3] with X_z = Z (HPL out)."""
    points = []
    for ui, vi, di in zip(u, v, disparity):
        z = proj[0, 0] * baseline / (di + 1e-5)
        w = z + proj[2, 3]
        x_cv = np.linalg.solve(proj[:, :3], np.array([ui * w, vi * w, w]) - proj[:, 3])
        points.append([-x_cv[0], -x_cv[1], x_cv[2]])
    return np.array(points)


def test_backprojection_matches_a_per_pixel_inverse_of_p_and_reprojects():
    rng = np.random.default_rng(3)
    h, w = 6, 9
    disp0 = rng.uniform(5.0, 60.0, (h, w)).astype(np.float32)
    disp1 = disp0 + rng.uniform(-1.0, 1.0, (h, w)).astype(np.float32)
    flow = rng.uniform(-5.0, 5.0, (h, w, 2)).astype(np.float32)
    valid0, valid1, flow_valid = (rng.random((3, h, w)) > 0.2)
    pts = scene_points(disp0, valid0, disp1, valid1, flow, flow_valid, RectifiedCamera.from_projection(P_RECT_02),
                       baseline=0.54, max_depth=1e9)
    rows, cols = np.nonzero(valid0 & valid1 & flow_valid)
    assert np.array_equal(pts.pixels, rows * w + cols)
    ref1 = reference_backprojection(cols, rows, disp0[rows, cols], P_RECT_02, 0.54)
    ref2 = reference_backprojection(cols + flow[rows, cols, 0], rows + flow[rows, cols, 1], disp1[rows, cols],
                                    P_RECT_02, 0.54)
    np.testing.assert_allclose(pts.pc1, ref1, rtol=0, atol=1e-5)
    np.testing.assert_allclose(pts.pc1 + pts.flow, ref2, rtol=0, atol=1e-5)
    # proj contract (docs/DESIGN.md): [u, v, 1] ∝ P · [S·p; 1] with S = diag(-1, -1, 1).
    homogeneous = np.c_[pts.pc1 * [-1, -1, 1], np.ones(len(pts.pc1))] @ P_RECT_02.T
    np.testing.assert_allclose(homogeneous[:, :2] / homogeneous[:, 2:], np.c_[cols, rows], atol=1e-3)


def test_depth_cut_applies_to_both_clouds():
    f_b = 721.5377 * 0.54
    depth0 = np.array([[10.0, 34.0, 36.0, 20.0]])
    depth1 = np.array([[10.0, 36.0, 20.0, 34.9]])
    ones = np.ones((1, 4), dtype=bool)
    pts = scene_points((f_b / depth0).astype(np.float32), ones, (f_b / depth1).astype(np.float32), ones,
                       np.zeros((1, 4, 2), np.float32), ones, RectifiedCamera.from_projection(P_RECT_02),
                       max_depth=35.0)
    assert pts.pixels.tolist() == [0, 3] and pts.valid_pixels == 4
    assert (pts.pc1[:, 2] < 35).all() and (pts.pc2[:, 2] < 35).all()


def test_non_rectified_projection_is_refused():
    bad = P_RECT_02.copy()
    bad[0, 1] = 0.5
    with pytest.raises(DataFormatError, match="calib.txt: P_rect_02 is not a rectified projection"):
        RectifiedCamera.from_projection(bad, "calib.txt")


# --- rigid fit ----------------------------------------------------------------------------------

def test_weighted_kabsch_matches_roma():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(200, 3)) * 5
    rotation, translation = random_pose(rng, 20.0, 2.0)
    q = p @ rotation.T + translation + rng.normal(size=p.shape) * 0.2
    weights = rng.uniform(0.1, 2.0, len(p))
    ours_r, ours_t = kabsch(p, q, weights)
    ref_r, ref_t = roma.rigid_points_registration(torch.from_numpy(p), torch.from_numpy(q),
                                                  weights=torch.from_numpy(weights))
    np.testing.assert_allclose(ours_r, ref_r.numpy(), atol=1e-10)
    np.testing.assert_allclose(ours_t, ref_t.numpy(), atol=1e-10)
    assert np.linalg.det(ours_r) == pytest.approx(1.0)


def test_robust_fit_ignores_a_moving_third_and_flags_it():
    rng = np.random.default_rng(1)
    n = 30000
    p = np.c_[rng.uniform(-15, 15, n), rng.uniform(-1.7, 3, n), rng.uniform(3, 35, n)]
    rotation, translation = random_pose(rng, 2.0, 1.0)
    q = p @ rotation.T + translation + rng.normal(size=p.shape) * 0.003
    moving = np.arange(n) < n // 3
    q[moving] += [0.4, 0.0, -0.3]
    fit = robust_rigid_fit(p.astype(np.float32), q.astype(np.float32), seed=0)
    assert rotation_error_deg(fit.pose[:3, :3], rotation) < 0.01
    assert np.linalg.norm(fit.pose[:3, 3] - translation) < 0.002
    assert not fit.inliers[moving].any() and fit.inliers[~moving].mean() > 0.999
    assert fit.rms_m == pytest.approx(0.003 * np.sqrt(3), rel=0.1)


# --- ground -------------------------------------------------------------------------------------

def test_height_rule_needs_both_clouds_below():
    pc1 = np.array([[0, -1.5, 5], [0, -1.5, 5], [0, -1.3, 5], [0, -1.4, 5]], dtype=np.float32)
    pc2 = np.array([[0, -1.5, 4], [0, -1.3, 4], [0, -1.5, 4], [0, -1.5, 4]], dtype=np.float32)
    assert ground.below_height(pc1, pc2, -1.4).tolist() == [True, False, False, False]


def test_ground_plane_found_under_walls_and_clutter():
    rng = np.random.default_rng(2)
    tilt = np.radians(3.0)  # the road pitched by 3°, 1.65 m below the camera
    normal = np.array([0.0, np.cos(tilt), np.sin(tilt)])
    road = np.c_[rng.uniform(-10, 10, 6000), np.zeros(6000), rng.uniform(3, 35, 6000)]
    road[:, 1] = (-1.65 - road[:, 2] * normal[2]) / normal[1] + rng.normal(0, 0.01, 6000)
    wall = np.c_[rng.uniform(-10, 10, 6000), rng.uniform(-1.6, 3, 6000), np.full(6000, 30.0)]
    clutter = np.c_[rng.uniform(-10, 10, 3000), rng.uniform(-1.5, 1, 3000), rng.uniform(3, 35, 3000)]
    plane = ground.fit_ground_plane(np.r_[road, wall, clutter])
    assert np.degrees(np.arccos(plane.normal @ normal)) < 0.2
    assert abs(plane.offset - 1.65) < 0.02
    assert plane.height(road).std() < 0.02


# --- the synthetic tree, end to end -------------------------------------------------------------

@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    out = tmp_path_factory.mktemp("kitti")
    return render_kitti_tree(out, seed=0, num_scenes=3)


def kitti_root(tree) -> Path:
    return Path(tree.root) / "data_scene_flow"


def mapping_file(tree) -> Path:
    return Path(tree.root) / "devkit" / "mapping" / "train_mapping.txt"


def run(tree, out: Path, **options):
    return convert_kitti(KittiOptions(root=kitti_root(tree), out=out, **options), created_by="test")


def read_pairs(path: Path) -> dict[str, dict]:
    with h5py.File(path, "r") as f:
        return {name: {**{k: g[k][()] for k in g}, **dict(g.attrs)} for name, g in f["pairs"].items()}


@pytest.fixture(scope="module")
def all_scenes_keep_ground(tree, tmp_path_factory):
    out = tmp_path_factory.mktemp("keep")
    run(tree, out, all_scenes=True, ground=GroundRule(keep=True))
    return read_pairs(out / "training.h5")


def test_selection_counts(tree, tmp_path):
    assert tree.kept_indices == [0, 2]  # the fixture's mapping leaves line 1 empty
    counts = {}
    for name, options in {"mapping": {"mapping": mapping_file(tree)}, "shipped": {},
                          "all": {"all_scenes": True}}.items():
        report = run(tree, tmp_path / name, **options)
        counts[name] = sorted(read_pairs(report.path))
    assert counts == {"mapping": ["000000", "000002"], "shipped": ["000002"],  # KEPT_SCENES has 2, not 0 or 1
                      "all": ["000000", "000001", "000002"]}


def test_pose_recovered_in_the_hpl_frame(tree, all_scenes_keep_ground):
    for scene in tree.scenes:
        pair = all_scenes_keep_ground[scene.name]
        rotation, translation = scene.pose_hpl[:3, :3], scene.pose_hpl[:3, 3]
        # The back-projection lands in a frame shifted by c from camera 2: t' = t − (R − I)·c.
        expected_t = translation - (rotation - np.eye(3)) @ CAM0_OFFSET_HPL
        assert rotation_error_deg(pair["pose"][:3, :3], rotation) < 0.05
        assert np.linalg.norm(pair["pose"][:3, 3] - expected_t) < 0.01
        assert pair["pose_inlier_fraction"] > 0.99 and pair["pose_rms_m"] < 0.01


def test_car_is_not_static_and_is_an_outlier(tree, all_scenes_keep_ground):
    for scene in tree.scenes:
        pair = all_scenes_keep_ground[scene.name]
        static, pose = pair["static"], pair["pose"]
        pc1 = pair["pc1"].astype(np.float64)
        residual = np.linalg.norm(pc1 @ pose[:3, :3].T + pose[:3, 3] - (pc1 + pair["flow"]), axis=1)
        car_pixels = (scene.object_id == 1).sum()
        assert 0 < (~static).sum() <= car_pixels
        assert (residual[~static] > pair["pose_threshold_m"]).all()
        assert (residual[static] < pair["pose_threshold_m"]).mean() > 0.99


def test_published_ground_rule_is_exact(tree, all_scenes_keep_ground, tmp_path):
    removed = read_pairs(run(tree, tmp_path, all_scenes=True).path)
    for name, kept in all_scenes_keep_ground.items():
        pc1, pc2 = kept["pc1"], kept["pc1"] + kept["flow"]
        rule = (pc1[:, 1] < -1.4) & (pc2[:, 1] < -1.4)
        assert rule.any() and np.array_equal(kept["ground"], rule)
        assert np.array_equal(removed[name]["pc1"], pc1[~rule])
        assert np.array_equal(removed[name]["static"], kept["static"][~rule])
        assert removed[name]["points_before_ground"] == len(pc1)


def test_ground_y(tree, all_scenes_keep_ground, tmp_path):
    lower = read_pairs(run(tree, tmp_path, all_scenes=True, ground=GroundRule(y_threshold=-1.6, keep=True)).path)
    for name, kept in all_scenes_keep_ground.items():
        pc1, pc2 = kept["pc1"], kept["pc1"] + kept["flow"]
        assert np.array_equal(lower[name]["ground"], (pc1[:, 1] < -1.6) & (pc2[:, 1] < -1.6))


def test_ground_plane(tmp_path):
    # A camera looking further down (cy = 30 of 160 rows) so that the road fills the lower image.
    road = render_kitti_tree(tmp_path / "road", seed=1, num_scenes=2, size=(240, 160, 721.5377, 120.0, 30.0))
    pairs = read_pairs(run(road, tmp_path / "out", all_scenes=True,
                           ground=GroundRule(plane_height=0.3, keep=True)).path)
    for pair in pairs.values():
        y1, y2 = pair["pc1"][:, 1], (pair["pc1"] + pair["flow"])[:, 1]
        # The road is 1.65 m below a level camera: 0.3 m above it is y = -1.35.
        assert pair["ground"][(y1 < -1.4) & (y2 < -1.4)].all()
        assert not pair["ground"][(y1 > -1.3) | (y2 > -1.3)].any()
        assert ((y1 < -1.4) & (y2 < -1.4)).sum() > 0.1 * len(y1)


def test_output_passes_prep_check_and_workers_agree(tree, tmp_path):
    one = run(tree, tmp_path / "one", all_scenes=True)
    two = run(tree, tmp_path / "two", all_scenes=True, workers=2)
    assert check_store(one.path).problems == []
    a, b = read_pairs(one.path), read_pairs(two.path)
    assert a.keys() == b.keys()
    for name in a:
        assert np.array_equal(a[name]["pc1"], b[name]["pc1"]) and np.array_equal(a[name]["pose"], b[name]["pose"])


def test_interrupted_run_resumes(tree, tmp_path):
    def stop_after_first(report):
        raise KeyboardInterrupt

    options = KittiOptions(root=kitti_root(tree), out=tmp_path, all_scenes=True)
    with pytest.raises(KeyboardInterrupt):
        convert_kitti(options, created_by="test", on_scene=stop_after_first)
    assert not (tmp_path / "training.h5").exists() and (tmp_path / "training.h5.partial").exists()
    report = convert_kitti(options, created_by="test")
    assert report.resumed == 1 and len(report.written) == 2
    assert sorted(read_pairs(report.path)) == ["000000", "000001", "000002"]


def test_baseline_scales_depth(tree, all_scenes_keep_ground, tmp_path):
    true_baseline = read_pairs(run(tree, tmp_path, all_scenes=True, baseline=0.5327,
                                   ground=GroundRule(keep=True)).path)
    for name, published in all_scenes_keep_ground.items():
        # Z = f·B/(d + 1e-5): with the same pixels kept, depths scale by the baseline ratio.
        np.testing.assert_allclose(true_baseline[name]["pc1"][:, 2], published["pc1"][:, 2] * (0.5327 / 0.54),
                                   rtol=1e-5)


def test_poor_fit_is_reported_and_written_without_pose(tree, tmp_path):
    root = tmp_path / "tree"
    shutil.copytree(tree.root, root)
    disp1 = root / "data_scene_flow/training/disp_occ_1/000001_10.png"
    rng = np.random.default_rng(0)
    scrambled = rng.uniform(14.0, 60.0, (96, 320))  # disparity at t+1 unrelated to the motion
    write_png(disp1, np.round(scrambled * 256).astype(np.uint16))
    out = tmp_path / "out"
    result = runner.invoke(app, ["prep", "kitti", str(root / "data_scene_flow"), "--out", str(out), "--all-scenes"])
    assert result.exit_code == 0, result.output
    assert "scene 000001: written without pose" in result.output and "1 without pose" in result.output
    pairs = read_pairs(out / "training.h5")
    assert "pose" not in pairs["000001"] and pairs["000001"]["pose_inlier_fraction"] < 0.5
    assert "pose" in pairs["000000"] and "pose" in pairs["000002"]


# --- the command line and bad input -------------------------------------------------------------

def test_cli_writes_and_reports(tree, tmp_path):
    result = runner.invoke(app, ["prep", "kitti", str(kitti_root(tree)), "--out", str(tmp_path),
                                 "--mapping", str(mapping_file(tree))])
    assert result.exit_code == 0, result.output
    assert "2 scenes written" in result.output and "pose inlier fraction" in result.output
    assert sorted(read_pairs(tmp_path / "training.h5")) == ["000000", "000002"]
    again = runner.invoke(app, ["prep", "kitti", str(kitti_root(tree)), "--out", str(tmp_path)])
    assert again.exit_code == 1 and "--overwrite" in again.output


def test_compression_changes_the_codec_not_the_values(tree, tmp_path):
    plain = read_pairs(run(tree, tmp_path / "plain", all_scenes=True).path)
    result = runner.invoke(app, ["prep", "kitti", str(kitti_root(tree)), "--out", str(tmp_path / "gzip"),
                                 "--all-scenes", "--compression", "gzip4+shuffle"])
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "gzip" / "training.h5") as f:
        assert f["pairs/000000/pc1"].compression == "gzip" and f["pairs/000000/pc1"].shuffle
    with h5py.File(tmp_path / "plain" / "training.h5") as f:
        assert f["pairs/000000/pc1"].compression is None
    packed = read_pairs(tmp_path / "gzip" / "training.h5")
    for name in plain:
        assert np.array_equal(plain[name]["pc1"], packed[name]["pc1"])
        assert np.array_equal(plain[name]["flow"], packed[name]["flow"])
    bad = runner.invoke(app, ["prep", "kitti", str(kitti_root(tree)), "--out", str(tmp_path / "bad"),
                              "--compression", "zstd"])
    assert bad.exit_code == 2 and "Invalid value for '--compression'" in bad.output
    assert not (tmp_path / "bad").exists()


def test_cli_refuses_two_ground_rules(tree, tmp_path):
    result = runner.invoke(app, ["prep", "kitti", str(kitti_root(tree)), "--out", str(tmp_path),
                                 "--ground-y", "-1.5", "--ground-plane", "0.3"])
    assert result.exit_code == 1 and "alternatives" in result.output
    result = runner.invoke(app, ["prep", "kitti", str(kitti_root(tree)), "--out", str(tmp_path), "--baseline", "0"])
    assert result.exit_code == 2 and "Invalid value for '--baseline': must be a positive number, got 0" in result.output


def write_png(path: Path, pixels: np.ndarray) -> None:
    assert cv2.imwrite(str(path), pixels)


def break_disparity_depth(root: Path) -> Path:
    path = root / "data_scene_flow/training/disp_occ_0/000002_10.png"
    write_png(path, np.full((96, 320), 40, np.uint8))
    return path


def break_flow_channels(root: Path) -> Path:
    path = root / "data_scene_flow/training/flow_occ/000002_10.png"
    write_png(path, np.full((96, 320), 2**15, np.uint16))
    return path


def break_obj_map_size(root: Path) -> Path:
    path = root / "data_scene_flow/training/obj_map/000002_10.png"
    write_png(path, np.zeros((95, 320), np.uint8))
    return path


def break_truncate(root: Path) -> Path:
    path = root / "data_scene_flow/training/disp_occ_1/000002_10.png"
    path.write_bytes(path.read_bytes()[:-200])
    return path


def break_scramble(root: Path) -> Path:
    path = root / "data_scene_flow/training/flow_occ/000002_10.png"
    data = bytearray(path.read_bytes())
    middle = len(data) // 2  # inside the image data: the chunk structure stays intact
    data[middle:middle + 64] = bytes(64)
    path.write_bytes(bytes(data))
    return path


def break_remove_file(root: Path) -> Path:
    path = root / "data_scene_flow/training/disp_occ_1/000002_10.png"
    path.unlink()
    return path


def break_calib_key(root: Path) -> Path:
    path = root / "data_scene_flow_calib/training/calib_cam_to_cam/000001.txt"
    path.write_text("".join(line for line in path.read_text().splitlines(keepends=True)
                            if not line.startswith("P_rect_02")))
    return path


def break_calib_size(root: Path) -> Path:
    path = root / "data_scene_flow_calib/training/calib_cam_to_cam/000002.txt"
    path.write_text(path.read_text().replace("S_rect_02: 3.200000e+02", "S_rect_02: 3.210000e+02"))
    return path


def break_calib_dir(root: Path) -> Path:
    path = root / "data_scene_flow_calib"
    shutil.rmtree(path)
    return path / "training" / "calib_cam_to_cam"


@pytest.mark.parametrize("breaker, problem", [
    (break_disparity_depth, "8-bit greyscale PNG, expected 16-bit greyscale"),
    (break_flow_channels, "16-bit greyscale PNG, expected 16-bit RGB"),
    (break_obj_map_size, "size 95x320"),
    (break_truncate, "truncated PNG"),
    (break_scramble, "corrupt PNG data"),
    (break_remove_file, "file not found"),
    (break_calib_key, "missing calibration key(s) P_rect_02"),
    (break_calib_size, "S_rect_02 = 321 96 (W H), but 000002_10.png is 320x96"),
    (break_calib_dir, "no calib_cam_to_cam folder"),
])
def test_bad_input_one_line_no_output(tree, tmp_path, breaker, problem):
    root = tmp_path / "tree"
    shutil.copytree(tree.root, root)
    path = breaker(root)
    out = tmp_path / "out"
    result = runner.invoke(app, ["prep", "kitti", str(root / "data_scene_flow"), "--out", str(out),
                                 "--all-scenes"])
    assert result.exit_code == 1
    errors = [line for line in result.output.splitlines() if "error" in line]
    assert len(errors) == 1 and errors[0].startswith("error: "), result.output
    assert problem in errors[0] and str(path) in errors[0], errors[0]
    assert "Traceback" not in result.output
    assert not out.exists() or list(out.iterdir()) == []


def test_resume_from_another_copy_of_the_tree_is_refused(tree, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(tree.root, copy)
    out = tmp_path / "out"

    def stop_after_first(report):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        convert_kitti(KittiOptions(root=kitti_root(tree), out=out, all_scenes=True), created_by="test",
                      on_scene=stop_after_first)
    partial = out / "training.h5.partial"
    before = partial.read_bytes()
    with pytest.raises(DataFormatError, match=f"^{partial}: earlier run has source_root="):
        convert_kitti(KittiOptions(root=copy / "data_scene_flow", out=out, all_scenes=True), created_by="test")
    assert partial.read_bytes() == before and sorted(p.name for p in out.iterdir()) == ["training.h5.partial"]


def test_interrupted_overwrite_puts_the_earlier_file_back(tree, tmp_path):
    from egoflow.data_prep.store.output_set import OutputInterrupted

    out = tmp_path / "out"
    run(tree, out)
    before = (out / "training.h5").read_bytes()

    def stop_after_first(report):
        raise KeyboardInterrupt

    options = KittiOptions(root=kitti_root(tree), out=out, all_scenes=True, overwrite=True)
    with pytest.raises(OutputInterrupted, match="the earlier training.h5 .* were put back"):
        convert_kitti(options, created_by="test", on_scene=stop_after_first)
    assert sorted(p.name for p in out.iterdir()) == ["training.h5"]  # no new .partial, no set-aside folder
    assert (out / "training.h5").read_bytes() == before
