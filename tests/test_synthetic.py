"""The synthetic scene generator: its own truth, read-back geometry of the raw trees, the §D2 quirks,
determinism, the HDF5 pairs and `egoflow prep synthetic`."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.io.calib import read_calib_cam_to_cam
from egoflow.data_prep.io.camera_data import read_camera_data
from egoflow.data_prep.io.flo import read_flo
from egoflow.data_prep.io.kitti_png import read_kitti_disparity, read_kitti_flow
from egoflow.data_prep.io.label_png import read_obj_map, read_occlusion
from egoflow.data_prep.io.pfm import read_pfm
from egoflow.data_prep.io.rgb_png import read_rgb
from egoflow.data_prep.io.train_mapping import read_train_mapping
from egoflow.data_prep.io.unused_files import read_unused_files
from egoflow.data_prep.rigid import rotation_angle_deg
from egoflow.data_prep.store.check import check_store
from egoflow.data_prep.store.reader import PairStore
from egoflow.data_prep.synthetic.camera import FT3D_FULL, Intrinsics
from egoflow.data_prep.synthetic.flying_objects import (
    CAMERA_ROTATION_DEG,
    CAMERA_TRANSLATION_M,
    MIN_MOVE_M,
    camera_motion,
    flying_objects_scene,
)
from egoflow.data_prep.synthetic.flyingthings_tree import render_flyingthings_tree
from egoflow.data_prep.synthetic.kitti_tree import render_kitti_tree
from egoflow.data_prep.synthetic.layouts import street_scene
from egoflow.data_prep.synthetic.pairs import PAIRS_FULL, synthetic_pair, write_synthetic_pairs
from egoflow.data_prep.synthetic.poses import relative_pose_hpl
from egoflow.data_prep.synthetic.render import scene_flow
from egoflow.data_prep.synthetic.world import Box, Cylinder, Plane, Sphere, World, cast_rays

N = np.diag([-1.0, 1.0, -1.0])  # Blender camera axes -> HPL (docs/DATA_SPEC.md §B5), written out independently


@pytest.fixture(scope="module")
def ft3d(tmp_path_factory):
    root = tmp_path_factory.mktemp("ft3d")
    return root, render_flyingthings_tree(root, seed=0, size="small")


@pytest.fixture(scope="module")
def kitti(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    return root, render_kitti_tree(root, seed=0, num_scenes=3)


def hpl_pose(left_1: np.ndarray, left_2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r1, t1, r2, t2 = left_1[:3, :3], left_1[:3, 3], left_2[:3, :3], left_2[:3, 3]
    return N @ r2.T @ r1 @ N, N @ r2.T @ (t1 - t2)


# --- ray casting against a plain per-ray, per-face reference --------------------------------------

def reference_hit(world: World, frame: float, origin: np.ndarray, direction: np.ndarray) -> tuple[float, int]:
    """Nearest (t, primitive) by intersecting each face plane and testing the hit inside the face."""
    best = (np.inf, -1)
    if direction[2] < 0 and -origin[2] / direction[2] > 0:
        best = (-origin[2] / direction[2], 0)
    for index, box in enumerate(world.solids, start=1):
        pose = box.pose(frame)
        o = pose[:3, :3].T @ (origin - pose[:3, 3])
        d = pose[:3, :3].T @ direction
        half = np.asarray(box.half_size)
        for axis in range(3):
            for sign in (-1.0, 1.0):
                if d[axis] == 0:
                    continue
                t = (sign * half[axis] - o[axis]) / d[axis]
                point = o + t * d
                others = [a for a in range(3) if a != axis]
                if t > 0 and np.all(np.abs(point[others]) <= half[others] + 1e-12) and t < best[0]:
                    best = (t, index)
    return best


def test_cast_rays_matches_per_face_reference():
    rng = np.random.default_rng(7)
    world = World(tuple(Box(tuple(rng.uniform([-4, 4, 0.5], [4, 12, 3])), tuple(rng.uniform(0.3, 1.5, 3)),
                            (0.5, 0.5, 0.5), yaw=float(rng.uniform(0, 3)), velocity=(0.2, -0.1, 0.05),
                            yaw_rate=0.05 * (i % 2)) for i in range(6)))
    origin = np.array([0.0, 0.0, 1.6])
    directions = rng.normal(size=(300, 3)) + [0.0, 2.0, 0.0]
    hits = cast_rays(world, 1.5, origin, directions)
    assert hits.hit.any() and (hits.primitive > 0).sum() > 30 and (hits.primitive == 0).sum() > 30
    for i, direction in enumerate(directions):
        t_ref, prim_ref = reference_hit(world, 1.5, origin, direction)
        assert hits.primitive[i] == prim_ref
        if prim_ref >= 0:
            assert abs(hits.t[i] - t_ref) < 1e-9 * max(1.0, t_ref)
    # Per-ray origins give the same answer as one shared origin.
    again = cast_rays(world, 1.5, np.tile(origin, (len(directions), 1)), directions)
    np.testing.assert_array_equal(again.primitive, hits.primitive)
    np.testing.assert_allclose(again.t[hits.hit], hits.t[hits.hit], rtol=1e-12)
    # Object ids: 0 for static primitives, 1.. for the moving boxes in order.
    assert world.object_ids == (1, 2, 3, 4, 5, 6)


# --- FlyingThings3D tree ----------------------------------------------------------------------------

def back_project(disparity, flow, change, intr):
    """HPL points of frame 1 and frame 2 from the subset files (negative disparities, baseline 1)."""
    u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    f = intr.focal

    def cloud(uu, vv, d):
        z = -f / d
        return np.stack([-(uu - intr.cx) * z / f, -(vv - intr.cy) * z / f, z], axis=-1)

    d = disparity.astype(np.float64)
    return cloud(u, v, d), cloud(u + flow[..., 0], v + flow[..., 1], d + change.astype(np.float64))


def check_occlusion(frame, flow, occluded, intr, depth2):
    """Independently of the generator's test: a pixel is visible in the next view iff the ray of the
    next camera through (u2, v2) first meets the same primitive at the moved point's depth ``depth2``
    (read back from the files; a nearer hit on the same solid is its own front hiding a turned point)."""
    u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    u2, v2 = u + flow[..., 0], v + flow[..., 1]
    finite = np.isfinite(flow).all(axis=-1)
    inside = finite & (u2 >= -0.5) & (u2 <= intr.width - 0.5) & (v2 >= -0.5) & (v2 <= intr.height - 0.5)
    assert occluded[finite & ~inside].all()
    nxt = frame.next_c2w_left
    rays = np.stack([(u2[inside] - intr.cx) / intr.focal, -(v2[inside] - intr.cy) / intr.focal,
                     -np.ones(int(inside.sum()))], axis=1) @ nxt[:3, :3].T
    hits = cast_rays(frame.world, frame.time + 1, nxt[:3, 3], rays)
    first = cast_rays(frame.world, frame.time, frame.c2w_left[:3, 3],
                      np.stack([(u[inside] - intr.cx) / intr.focal, -(v[inside] - intr.cy) / intr.focal,
                                -np.ones(int(inside.sum()))], axis=1) @ frame.c2w_left[:3, :3].T)
    visible = (hits.primitive == first.primitive) & (np.abs(hits.t - depth2[inside]) < 0.02)
    disagree = np.count_nonzero(visible == occluded[inside])
    assert disagree <= 0.005 * visible.size
    return int((~visible).sum()), visible.size  # hidden inside the image, and all inside


@pytest.fixture(scope="module")
def ft3d_things(tmp_path_factory):
    root = tmp_path_factory.mktemp("ft3d_things")
    return root, render_flyingthings_tree(root, seed=0, size="small", scenes="flyingthings")


@pytest.mark.parametrize("tree, min_static", [("ft3d", 0.5), ("ft3d_things", 0.0)])
def test_flyingthings_read_back_gives_exact_pose_and_flow(tree, min_static, request):
    root, truth = request.getfixturevalue(tree)
    intr = truth.intrinsics
    checked_moving = 0
    occlusion = [0, 0]
    for (split, index), frame in sorted(truth.frames.items()):
        if not frame.has_into_future:
            continue
        base = root / "subset" / split
        name = f"{index:07d}"
        disparity = read_pfm(base / "disparity" / "left" / f"{name}.pfm")
        change = read_pfm(base / "disparity_change" / "left" / "into_future" / f"{name}.pfm")
        flow = read_flo(base / "flow" / "left" / "into_future" / f"{name}.flo")
        occluded = read_occlusion(base / "flow_occlusions" / "left" / "into_future" / f"{name}.png")
        disparity_occluded = read_occlusion(base / "disparity_occlusions" / "left" / f"{name}.png")
        np.testing.assert_array_equal(disparity_occluded, frame.disparity_occluded)
        assert read_rgb(base / "image_clean" / "left" / f"{name}.png").shape == (intr.height, intr.width, 3)
        assert (disparity < 0).all()  # stored negative, as the subset does
        u = np.arange(intr.width)[None, :]
        assert disparity_occluded[u + disparity < 0].all()  # the point leaves the right image
        assert disparity_occluded[u + disparity >= 0].any()  # and some are hidden behind others
        np.testing.assert_allclose(-intr.focal * truth.baseline / disparity, frame.depth, rtol=1e-6)
        np.testing.assert_array_equal(occluded, frame.flow_occluded)

        p1, p2 = back_project(disparity, flow, change, intr)
        cameras = read_camera_data(root / "camera_data" / frame.scene.name / "camera_data.txt")
        nxt = frame.next_c2w_left if frame.frame + 1 not in cameras else cameras[frame.frame + 1].left
        rot, trans = hpl_pose(cameras[frame.frame].left, nxt)
        np.testing.assert_allclose(frame.exact_pose_hpl[:3, :3], rot, atol=1e-12)
        np.testing.assert_allclose(frame.exact_pose_hpl[:3, 3], trans, atol=1e-12)

        hidden, seen = check_occlusion(frame, flow, occluded, intr, p2[..., 2])
        occlusion[0] += hidden
        occlusion[1] += seen
        usable = ~occluded & np.isfinite(flow).all(axis=-1)
        static = usable & frame.static
        residual = p2 - (p1 @ rot.T + trans)
        assert static.sum() > min_static * static.size
        assert np.linalg.norm(residual[static], axis=-1).max() < 1e-4
        # Moving objects: p2 = N R2ᵀ (M·P − t2), with P the frame-1 point in the world.
        c2w_1 = cameras[frame.frame].left
        world = (p1 @ N) @ c2w_1[:3, :3].T + c2w_1[:3, 3]
        for oid, motion in frame.object_motions.items():
            sel = usable & (frame.object_id == oid)
            if not sel.any():  # out of view or hidden in this frame
                continue
            moved = world[sel] @ motion[:3, :3].T + motion[:3, 3]
            expected = ((moved - nxt[:3, 3]) @ nxt[:3, :3]) @ N
            assert np.linalg.norm(p2[sel] - expected, axis=-1).max() < 1e-4
            checked_moving += int(sel.sum())
            assert np.linalg.norm(residual[sel], axis=-1).max() > 1e-2  # they really move
    assert checked_moving > 100
    assert occlusion[0] > 0.02 * occlusion[1]  # there is real occlusion inside the images


def test_flyingthings_quirks_and_counts(ft3d):
    root, truth = ft3d
    assert truth.counts("train") == {"frames": 11, "into_future": 9, "exact_pose": 8, "paper_pose": 8,
                                     "paper_wrong_pose": 1, "missing_pose": 1}
    assert truth.indices("train", "into_future") == [0, 1, 2, 4, 5, 6, 7, 8, 9]
    assert truth.indices("train", "paper_pose") == [0, 1, 2, 4, 5, 6, 7, 8]
    assert truth.indices("train", "paper_wrong_pose") == [6]
    assert truth.indices("train", "missing_pose") == [9]
    assert truth.counts("val") == {"frames": 3, "into_future": 2, "exact_pose": 2, "paper_pose": 2,
                                   "paper_wrong_pose": 0, "missing_pose": 0}
    expected_scenes = ["TRAIN/A/0000"] * 4 + ["TRAIN/A/0001"] * 3 + ["TRAIN/B/0000"] * 4
    assert [truth.frames[("train", i)].scene.name for i in range(11)] == expected_scenes
    assert (truth.frames[("train", 0)].scene.name, truth.frames[("train", 0)].frame) == ("TRAIN/A/0000", 6)

    # Files on disk: the five left items per index, into_future only where the next frame exists.
    for split, count in (("train", 11), ("val", 3)):
        base = root / "subset" / split
        assert sorted(p.stem for p in (base / "disparity" / "left").iterdir()) == [f"{i:07d}" for i in range(count)]
        future = sorted(int(p.stem) for p in (base / "flow" / "left" / "into_future").iterdir())
        assert future == truth.indices(split, "into_future")
    unused = read_unused_files(root / "all_unused_files.txt")
    left = {(e.split, e.letter, e.scene, e.frame) for e in unused if e.view == "left"}
    assert left == {("TRAIN", "A", 1, 9)} | {("TRAIN", "A", 2, k) for k in range(6, 10)}
    assert len(unused) == 2 * len(left)

    # The cross-scene pair: index 6 is A/0001 frame 8 -> 9 (unused), its paper pose is B/0000 frame 6's.
    six = truth.frames[("train", 6)]
    assert (six.scene.name, six.frame, six.has_into_future) == ("TRAIN/A/0001", 8, True)
    wrong_rot, wrong_t = hpl_pose(six.c2w_left, truth.frames[("train", 7)].c2w_left)
    np.testing.assert_allclose(six.paper_pose_hpl[:3, 3], wrong_t, atol=1e-12)
    assert np.abs(six.paper_pose_hpl - six.exact_pose_hpl).max() > 1e-2

    cameras = read_camera_data(root / "camera_data" / "TRAIN" / "B" / "0000" / "camera_data.txt")
    assert sorted(cameras) == [6, 7, 8]  # no Frame 9 block
    assert sorted(read_camera_data(root / "camera_data" / "TRAIN" / "A" / "0002" / "camera_data.txt")) == [6, 7, 8, 9]
    for camera in cameras.values():
        offset = np.linalg.inv(camera.left) @ camera.right
        baseline = np.eye(4)
        baseline[0, 3] = 1.0  # right = left · translation(1, 0, 0)
        np.testing.assert_allclose(offset, baseline, atol=1e-9)
        rot = camera.left[:3, :3]
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-10)
        np.testing.assert_allclose(rot[:, 1], [0, 0, 1], atol=1e-10)  # local +y is world up

    # NaN in a few pixels of one .flo, exactly where the truth says; nowhere else.
    nan_flow = read_flo(root / "subset" / "train" / "flow" / "left" / "into_future" / "0000000.flo")
    bad = np.argwhere(~np.isfinite(nan_flow).all(axis=-1))
    np.testing.assert_array_equal(bad, truth.frames[("train", 0)].nan_pixels)
    assert len(bad) == 5
    assert np.isfinite(read_flo(root / "subset" / "train" / "flow" / "left" / "into_future" / "0000001.flo")).all()
    # A region beyond 35 m; and every pixel sees a surface.
    assert all(np.isfinite(f.depth).all() for f in truth.frames.values())
    assert sum(int((f.depth > 35).sum()) for f in truth.frames.values()) > 50


def test_flyingthings_tree_is_deterministic_by_seed(ft3d, tmp_path):
    root, _ = ft3d
    render_flyingthings_tree(tmp_path / "same", seed=0)
    render_flyingthings_tree(tmp_path / "other", seed=1)
    files = sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "same") for p in (tmp_path / "same").rglob("*") if p.is_file())
    for rel in files:
        assert (root / rel).read_bytes() == (tmp_path / "same" / rel).read_bytes(), rel
    disparity = Path("subset/train/disparity/left/0000000.pfm")
    assert (root / disparity).read_bytes() != (tmp_path / "other" / disparity).read_bytes()


def test_extra_scenes_keep_the_fixture_indices(tmp_path):
    truth = render_flyingthings_tree(tmp_path, seed=0, extra_train_scenes=1, extra_val_scenes=1)
    assert truth.indices("train", "paper_wrong_pose") == [6]
    assert truth.counts("train")["into_future"] == 9 + 9
    assert truth.counts("val")["into_future"] == 2 + 9
    assert truth.frames[("train", 11)].scene.name == "TRAIN/C/0000"
    assert truth.frames[("val", 3)].scene.name == "TEST/B/0000"


# --- KITTI tree -------------------------------------------------------------------------------------

def kabsch(p1: np.ndarray, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mu1, mu2 = p1.mean(0), p2.mean(0)
    u, _, vt = np.linalg.svd((p1 - mu1).T @ (p2 - mu2))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, mu2 - rot @ mu1


def test_kitti_read_back_respects_encodings_and_geometry(kitti):
    root, truth = kitti
    training = root / "data_scene_flow" / "training"
    assert read_train_mapping(root / "devkit" / "mapping" / "train_mapping.txt")[1] == ""
    assert truth.kept_indices == [0, 2]
    for scene in truth.scenes:
        name = f"{scene.name}_10.png"
        calib_path = root / "data_scene_flow_calib" / "training" / "calib_cam_to_cam" / f"{scene.name}.txt"
        calib = read_calib_cam_to_cam(calib_path, keys=("P_rect_02", "S_rect_02", "P_rect_03"))
        assert "calib_time: 09-Jan-2012 13:57:47" in calib_path.read_text()
        np.testing.assert_array_equal(calib["P_rect_02"], scene.p_rect_02)
        p = calib["P_rect_02"]
        f, cx, cy = p[0, 0], p[0, 2], p[1, 2]
        assert f == 721.5377 and abs(p[0, 3] - 0.06 * f) < 1e-4 and p[1, 1] == f
        np.testing.assert_array_equal(calib["S_rect_02"], [320, 96])

        disp0, valid0 = read_kitti_disparity(training / "disp_occ_0" / name)
        disp1, valid1 = read_kitti_disparity(training / "disp_occ_1" / name)
        flow, valid_flow = read_kitti_flow(training / "flow_occ" / name)
        obj = read_obj_map(training / "obj_map" / name)
        assert read_rgb(training / "image_2" / f"{scene.name}_11.png").shape == (96, 320, 3)
        sky = ~np.isfinite(scene.depth)
        assert sky.any() and not valid0[sky].any() and not valid_flow[sky].any()
        np.testing.assert_array_equal(obj, (scene.object_id == 1).astype(np.uint8))
        assert (obj == 1).sum() > 100
        # Quantisation: disparity to 1/512 px (round(d·256)), flow to 1/128 px (round(f·64)).
        assert np.abs(disp0[valid0] - f * 0.54 / scene.depth[valid0]).max() <= 1 / 512 + 1e-6

        # Back-project in camera-2 axes (P_rect_02 without its offset term), HPL.
        u, v = np.meshgrid(np.arange(320.0), np.arange(96.0))
        ok = valid0 & valid1 & valid_flow

        def cloud(uu, vv, d):
            z = f * 0.54 / d[ok]
            return np.stack([-(uu[ok] - cx) * z / f, -(vv[ok] - cy) * z / f, z], axis=1)

        p1 = cloud(u, v, disp0)
        p2 = cloud(u + flow[..., 0], v + flow[..., 1], disp1)
        static = obj[ok] == 0
        rot, trans = scene.pose_hpl[:3, :3], scene.pose_hpl[:3, 3]
        residual = np.linalg.norm(p2 - (p1 @ rot.T + trans), axis=1)
        near = p1[:, 2] < 35
        assert np.median(residual[static & near]) < 0.01
        assert np.median(residual[~static]) > 0.2  # the car moves on its own
        fit_rot, fit_t = kabsch(p1[static & near], p2[static & near])
        angle = rotation_angle_deg(fit_rot.T @ rot)
        assert angle < 0.05 and np.linalg.norm(fit_t - trans) < 0.01
        # Ego-motion as specified: ~1 m forward (HPL z decreases for static points), ~1° yaw.
        assert -1.25 < trans[2] < -0.75
        assert 0.5 < rotation_angle_deg(rot) < 1.5


# --- HDF5 pairs ---------------------------------------------------------------------------------------

def test_synthetic_pairs_truth_and_determinism(tmp_path):
    paths = write_synthetic_pairs(tmp_path, pairs=5, seed=3, points=1024)
    assert [p.name for p in paths] == ["train.h5", "val.h5"]
    train, val = PairStore(paths[0]), PairStore(paths[1])
    assert (len(train), len(val)) == (4, 1)
    assert train.attrs["dataset"] == "synthetic" and train.attrs["frame"] == "hpl"
    for store in (train, val):
        assert check_store(store.path).ok
        for pid in store.ids:
            pair = store[pid]
            pc2 = pair.pc1 + pair.flow
            assert pair.pc1.shape == (1024, 3)
            assert (pair.pc1[:, 2] < 35).all() and (pc2[:, 2] < 35).all() and (pair.pc1[:, 2] > 0).all()
            rot, trans = pair.pose[:3, :3], pair.pose[:3, 3]
            residual = np.linalg.norm(pc2 - (pair.pc1 @ rot.T + trans), axis=1)
            static = pair.masks["static"]
            assert residual[static].max() < 1e-4
            assert 0 < (~static).sum() and np.median(residual[~static]) > 1e-2
            assert tuple(pair.image_size) == (90, 160)
            # proj maps S·p to pixels inside the image.
            uvw = (pair.pc1 * [-1, -1, 1]) @ pair.proj[:, :3].T + pair.proj[:, 3]
            uv = uvw[:, :2] / uvw[:, 2:]
            assert (uv > -0.5).all() and (uv[:, 0] < 160).all() and (uv[:, 1] < 90).all()
    a, b, c = (synthetic_pair(3, "train", 1, points=512), synthetic_pair(3, "train", 1, points=512),
               synthetic_pair(4, "train", 1, points=512))
    np.testing.assert_array_equal(a.pc1, b.pc1)
    np.testing.assert_array_equal(a.flow, b.flow)
    assert a.pc1.shape != c.pc1.shape or not np.array_equal(a.pc1, c.pc1)
    assert not np.array_equal(synthetic_pair(3, "val", 1, points=512).pose, a.pose)
    np.testing.assert_array_equal(train["0000001"].pc1, synthetic_pair(3, "train", 1, points=1024).pc1)


def test_scenes_vary_with_the_seed():
    poses = [street_scene(np.random.default_rng(s), 1.0).camera.c2w(1.0) for s in range(4)]
    assert all(not np.allclose(poses[0], p) for p in poses[1:])


# --- FlyingThings3D-like scenes ------------------------------------------------------------------------

TINY = Intrinsics(64, 36, 70.0, 31.5, 17.5)  # FlyingThings3D's field of view, fast


def inside(solid, frame: float, points: np.ndarray, grow: float = 0.0) -> np.ndarray:
    """Plain inside test of world points (n, 3), in the solid's own frame, the solid grown by ``grow``."""
    pose = solid.pose(frame)
    local = (points - pose[:3, 3]) @ pose[:3, :3]
    if isinstance(solid, Box):
        return (np.abs(local) <= np.asarray(solid.half_size) + grow).all(axis=1)
    if isinstance(solid, Sphere):
        return np.linalg.norm(local, axis=1) <= solid.radius + grow
    radial = np.hypot(local[:, 0], local[:, 1])
    return (radial <= solid.radius + grow) & (np.abs(local[:, 2]) <= solid.half_height + grow)


def test_cast_rays_curved_solids_and_planes_match_ray_marching():
    rng = np.random.default_rng(3)
    solids = []
    for i in range(6):
        common = dict(colour=(0.5, 0.5, 0.5), tilt=tuple(rng.uniform(-1, 1, 3)), velocity=(0.1, 0.2, 0.0),
                      spin=tuple(rng.uniform(-0.1, 0.1, 3)))
        centre = tuple(rng.uniform([-3, 4, 0.5], [3, 9, 3]))
        solids.append(Sphere(centre, float(rng.uniform(0.4, 1.2)), **common) if i % 2 else
                      Cylinder(centre, float(rng.uniform(0.3, 1.0)), float(rng.uniform(0.3, 1.2)), **common))
    wall = Plane((0.0, 12.0, 0.0), (0.0, -1.0, 0.0), (0.9, 0.9, 0.9))
    world = World(tuple(solids), ground=False, planes=(wall,))
    origin = np.array([0.0, 0.0, 1.6])
    directions = rng.normal(size=(250, 3)) * 0.35 + [0.0, 1.0, 0.0]
    hits = cast_rays(world, 1.3, origin, directions)
    step = 2e-3
    t_grid = np.arange(step, 20.0, step)
    agreed = 0
    for i, direction in enumerate(directions):
        points = origin + t_grid[:, None] * direction
        first = []
        for solid in solids:
            inner = inside(solid, 1.3, points)
            first.append(t_grid[np.argmax(inner)] if inner.any() else np.inf)
        t, prim = hits.t[i], hits.primitive[i]
        assert min(first) >= t - step  # marching finds no solid before the cast hit
        if 1 <= prim <= len(solids):
            # The hit lies on that solid's surface (grazing hits can be shorter than the marching step).
            hit_point = (origin + t * direction)[None]
            solid = solids[prim - 1]
            assert inside(solid, 1.3, hit_point, grow=1e-9)[0] and not inside(solid, 1.3, hit_point, grow=-1e-6)[0]
            agreed += int(int(np.argmin(first)) == prim - 1 and abs(min(first) - t) <= step)
        elif prim == len(solids) + 1:  # the wall: t = distance to the plane along the ray
            assert abs(t - (12.0 - origin[1]) / direction[1]) < 1e-9
        else:  # nothing: the ray points away from the one-sided wall
            assert direction[1] <= 0 and prim == -1
    on_wall = hits.primitive == len(solids) + 1
    assert agreed > 30 and on_wall.sum() > 30
    assert (hits.object_id[on_wall] == 0).all() and (hits.normal[on_wall] == [0.0, -1.0, 0.0]).all()


def test_flyingthings_scenes_objects_and_motion_ranges():
    kinds = set()
    for seed in range(30):
        scene = flying_objects_scene(np.random.default_rng(seed), 1.0)
        world = scene.world
        assert 10 <= len(world.solids) <= 25
        assert world.object_ids == tuple(range(1, len(world.solids) + 1))  # every object moves
        assert len(world.planes) == 5 and world.ground  # the room: floor, back, rear, sides, ceiling
        c2w_mid = scene.camera.c2w(0.5)
        back = min(float(np.dot(np.asarray(p.point) - c2w_mid[:3, 3], -np.asarray(p.normal))) for p in world.planes)
        assert back >= 10.0  # no wall nearer than the rear one
        for solid in world.solids:
            kinds.add(type(solid).__name__)
            motion = solid.motion(0.0, 1.0)
            angle = rotation_angle_deg(motion[:3, :3])
            assert 0.0 < angle <= 10.0 + 1e-9
            assert 0.5 - 1e-9 <= np.linalg.norm(np.asarray(solid.velocity)) <= 1.0 + 1e-9
            extent = (2 * np.asarray(solid.half_size) if isinstance(solid, Box) else
                      [2 * solid.radius] + ([2 * solid.half_height] if isinstance(solid, Cylinder) else []))
            assert np.all((np.asarray(extent) >= 0.3 - 1e-9) & (np.asarray(extent) <= 3.0 + 1e-9))
            # Placed 3-30 m in front of the camera at the middle frame.
            centre = solid.pose(0.5)[:3, 3]
            depth = -(c2w_mid[:3, :3].T @ (centre - c2w_mid[:3, 3]))[2]  # Blender camera looks along -z
            assert 3.0 - 1e-6 <= depth <= 30.0 + 1e-6
    assert kinds == {"Box", "Sphere", "Cylinder"}


def test_camera_motion_draws_match_flyingthings_medians_and_tails():
    rng = np.random.default_rng(0)
    spins, velocities = zip(*(camera_motion(rng) for _ in range(4000)))
    angles = np.degrees(np.linalg.norm(spins, axis=1))
    lengths = np.linalg.norm(velocities, axis=1)
    assert abs(np.median(angles) / 2.5 - 1) < 0.1 and abs(np.median(lengths) / 0.2 - 1) < 0.1
    assert angles.max() > 6.0 and lengths.max() > 1.0  # the broad tails
    assert (angles >= CAMERA_ROTATION_DEG[2]).all() and (angles <= CAMERA_ROTATION_DEG[3]).all()
    assert (lengths >= CAMERA_TRANSLATION_M[2]).all() and (lengths <= CAMERA_TRANSLATION_M[3]).all()
    assert np.quantile(angles, 0.1) < 1.2 and np.quantile(lengths, 0.9) > 0.5
    # The camera path turns by exactly |spin| and moves by |velocity| from any frame to the next.
    scene = flying_objects_scene(np.random.default_rng(5), 9.0)
    for frame in (0.0, 4.0):
        pose = relative_pose_hpl(scene.camera.c2w(frame), scene.camera.c2w(frame + 1))
        angle = np.radians(rotation_angle_deg(pose[:3, :3]))
        assert abs(angle - np.linalg.norm(scene.camera.spin)) < 1e-9
        assert abs(np.linalg.norm(pose[:3, 3]) - np.linalg.norm(scene.camera.velocity)) < 1e-9


def test_flyingthings_pairs_deterministic_static_mask_is_the_5cm_test():
    pairs = [synthetic_pair(7, "train", i, scenes="flyingthings", intr=TINY, points=600) for i in range(4)]
    again = synthetic_pair(7, "train", 1, scenes="flyingthings", intr=TINY, points=600)
    for name in ("pc1", "flow", "pose"):
        np.testing.assert_array_equal(getattr(again, name), getattr(pairs[1], name))
    np.testing.assert_array_equal(again.masks["static"], pairs[1].masks["static"])
    other = synthetic_pair(8, "train", 1, scenes="flyingthings", intr=TINY, points=600)
    assert not np.array_equal(other.pose, pairs[1].pose)
    assert not np.array_equal(synthetic_pair(7, "val", 1, scenes="flyingthings", intr=TINY, points=600).pose,
                              pairs[1].pose)
    moving = 0
    for pair in pairs:
        assert pair.pc1.shape == (600, 3)
        assert (pair.pc1[:, 2] < 35).all() and (pair.pc1[:, 2] + pair.flow[:, 2] < 35).all()
        residual = np.linalg.norm(pair.pc1 @ pair.pose[:3, :3].T + pair.pose[:3, 3] - (pair.pc1 + pair.flow), axis=1)
        static = pair.masks["static"]
        assert residual[static].max() < 1e-4
        # Every point of a moving object moves at least MIN_MOVE_M: the mask and the 5 cm test agree.
        assert residual[~static].min() > MIN_MOVE_M - 1e-4
        moving += int((~static).sum())
    assert moving > 100


def test_occlusion_marks_a_point_an_object_moves_in_front_of():
    """The centre pixel sees a wall at 10 m; between the frames a sphere moves across its line of sight."""
    wall = Plane((0.0, 10.0, 0.0), (0.0, -1.0, 0.0), (0.8, 0.8, 0.8))
    sphere = Sphere((-3.0, 5.0, 1.5), 0.8, (0.9, 0.1, 0.1), velocity=(3.0, 0.0, 0.0))
    world = World((sphere,), planes=(wall,))
    intr = Intrinsics(33, 33, 30.0, 16.0, 16.0)
    c2w = np.eye(4)
    c2w[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]  # looking along +y
    c2w[:3, 3] = [0.0, 0.0, 1.5]
    truth = scene_flow(world, intr, 0.0, c2w, c2w)
    assert truth.view.object_id[16, 16] == 0 and abs(truth.view.depth[16, 16] - 10.0) < 1e-9
    assert truth.occluded[16, 16] and not truth.out_of_view[16, 16]
    assert not truth.occluded[16, 32] and not truth.occluded[2, 16]  # the wall far from the sphere's path
    # The sphere's own points (moved with it) stay visible.
    assert not truth.occluded[truth.view.object_id == 1].all()


@pytest.mark.skipif(not os.environ.get("EGOFLOW_FULL_RENDER"), reason="960x540 render; set EGOFLOW_FULL_RENDER=1")
def test_full_size_pair_truth():
    assert PAIRS_FULL == FT3D_FULL
    pair = synthetic_pair(0, "train", 0, intr=PAIRS_FULL, points=20000)
    residual = np.linalg.norm(pair.pc1 + pair.flow - (pair.pc1 @ pair.pose[:3, :3].T + pair.pose[:3, 3]), axis=1)
    assert residual[pair.masks["static"]].max() < 1e-4


# --- CLI ----------------------------------------------------------------------------------------------

runner = CliRunner()


def test_cli_writes_readable_pair_files(tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["prep", "synthetic", str(out), "--pairs", "6", "--seed", "2", "--points", "300"])
    assert result.exit_code == 0, result.output
    assert "train.h5" in result.output
    stores = [PairStore(out / "train.h5"), PairStore(out / "val.h5")]
    assert [len(s) for s in stores] == [5, 1]
    assert stores[0][0].pc1.shape == (300, 3) and stores[0].attrs["seed"] == 2
    for store in stores:
        store.close()
    # A rerun resumes (nothing to do); other settings without --overwrite are refused in one line.
    assert runner.invoke(app, ["prep", "synthetic", str(out), "--pairs", "6", "--seed", "2",
                               "--points", "300"]).exit_code == 0
    refused = runner.invoke(app, ["prep", "synthetic", str(out), "--pairs", "6", "--seed", "9", "--points", "300"])
    assert refused.exit_code == 1 and "seed" in refused.output and "Traceback" not in refused.output
    assert runner.invoke(app, ["prep", "synthetic", str(out), "--pairs", "6", "--seed", "9", "--points", "300",
                               "--overwrite"]).exit_code == 0


def test_cli_flyingthings_scenes(tmp_path):
    out = tmp_path / "things"
    args = ["prep", "synthetic", str(out), "--scenes", "flyingthings", "--pairs", "2", "--points", "400",
            "--val-fraction", "0.5"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    with PairStore(out / "train.h5") as store:
        assert store.attrs["generator"] == "egoflow.synthetic.flyingthings v1"
        assert tuple(store[0].image_size) == (180, 320) and store[0].pc1.shape == (400, 3)
        np.testing.assert_array_equal(store[0].pc1, synthetic_pair(0, "train", 0, scenes="flyingthings",
                                                                   points=400).pc1)
    # Another scene kind into the same files is a change of settings.
    refused = runner.invoke(app, args[:4] + ["street"] + args[5:])
    assert refused.exit_code == 1 and "generator" in refused.output and "Traceback" not in refused.output
    refused = runner.invoke(app, ["prep", "synthetic", str(tmp_path / "k"), "--raw", "kitti", "--scenes",
                                  "flyingthings"])
    assert refused.exit_code == 1 and "--scenes flyingthings" in refused.output
    assert not (tmp_path / "k").exists()


def test_cli_raw_trees_and_refusals(tmp_path):
    out = tmp_path / "ft"
    result = runner.invoke(app, ["prep", "synthetic", str(out), "--raw", "flyingthings"])
    assert result.exit_code == 0, result.output
    assert len(list((out / "subset" / "train" / "flow" / "left" / "into_future").iterdir())) == 9
    refused = runner.invoke(app, ["prep", "synthetic", str(out), "--raw", "flyingthings"])
    assert refused.exit_code == 1 and "--overwrite" in refused.output
    assert runner.invoke(app, ["prep", "synthetic", str(out), "--raw", "flyingthings", "--overwrite"]).exit_code == 0
    # --overwrite never deletes a directory that is not a synthetic tree.
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("keep me")
    refused = runner.invoke(app, ["prep", "synthetic", str(foreign), "--raw", "kitti", "--overwrite"])
    assert refused.exit_code == 1 and (foreign / "thesis.tex").read_text() == "keep me"
    result = runner.invoke(app, ["prep", "synthetic", str(tmp_path / "kitti"), "--raw", "kitti", "--pairs", "2"])
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "kitti" / "data_scene_flow" / "training" / "obj_map").iterdir())) == 2
    assert not list(tmp_path.glob("*.partial"))
