"""`egoflow prep flyingthings` end to end on the synthetic FlyingThings3D tree (docs/DATA_SPEC.md §D2).

The tree's truth (subset index -> scene and frame, poses, static pixels) comes from the generator,
which renders by ray casting; the converter only sees the raw files. Back-projection is compared
with a plain per-pixel reference written out below.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.data_prep.camera import Intrinsics
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.flyingthings.check_poses import check_poses
from egoflow.data_prep.flyingthings.convert import ConvertSettings, convert_split, source_attrs
from egoflow.data_prep.store.compression import parse_compression
from egoflow.data_prep.flyingthings.index import build_subset_index, subset_future_indices
from egoflow.data_prep.flyingthings.plan import plan_split
from egoflow.data_prep.flyingthings.poses import relative_pose_bl, relative_pose_hpl
from egoflow.data_prep.io.camera_data import read_camera_data, write_camera_data
from egoflow.data_prep.io.flo import read_flo
from egoflow.data_prep.io.label_png import read_occlusion
from egoflow.data_prep.io.pfm import read_pfm, write_pfm
from egoflow.data_prep.io.unused_files import read_unused_files
from egoflow.data_prep.store.reader import PairStore
from egoflow.data_prep.synthetic.flyingthings_tree import render_flyingthings_tree

SMALL = Intrinsics(focal=105.0, cx=47.5, cy=26.5)
MAX_DEPTH = 35.0


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("ft3d")
    truth = render_flyingthings_tree(root, seed=0, size="small")
    return root, truth


def run_cli(root: Path, out: Path, *extra: str, workers: int = 0):
    args = ["prep", "flyingthings", str(root / "subset"), "--camera-data", str(root / "camera_data"),
            "--unused-files", str(root / "all_unused_files.txt"), "--out", str(out),
            "--preset", "flyingthings3d_small", "--workers", str(workers), *extra]
    return CliRunner().invoke(app, args)


@pytest.fixture(scope="module")
def converted(tree, tmp_path_factory):
    """The tree converted with default settings (exact pairing) by two worker processes."""
    root, _ = tree
    out = tmp_path_factory.mktemp("out")
    result = run_cli(root, out, workers=2)
    assert result.exit_code == 0, result.output
    return out, result.output


def file_content(path: Path) -> dict:
    """Everything stored, except the command line that made it."""
    with PairStore(path) as store:
        attrs = {k: v for k, v in store.attrs.items() if k != "created_by"}
        pairs = {pid: store[pid] for pid in store.ids}
    return {"attrs": attrs, "pairs": {pid: (r.pc1, r.flow, r.pose, r.source, r.proj, r.image_size, r.attrs)
                                      for pid, r in pairs.items()}}


def assert_same_content(a: dict, b: dict) -> None:
    assert a["attrs"] == b["attrs"]
    assert sorted(a["pairs"]) == sorted(b["pairs"])
    for pid, fields in a["pairs"].items():
        for x, y in zip(fields, b["pairs"][pid]):
            if isinstance(x, np.ndarray) or x is None:
                assert (x is None and y is None) or np.array_equal(x, y), pid
            else:
                assert x == y, pid


def leftover_shared_memory() -> list[Path]:
    """Shared-memory blocks of this process's conversions that were never unlinked."""
    return list(Path("/dev/shm").glob(f"egoflow-ft-{os.getpid()}-*"))


def reference_backprojection(split_dir: Path, index: int, cam: Intrinsics, max_depth: float):
    """Pixel by pixel, the obvious way: (pc1, flow, pixels) in row-major pixel order."""
    name = f"{index:07d}"
    disparity = read_pfm(split_dir / "disparity/left" / f"{name}.pfm")
    change = read_pfm(split_dir / "disparity_change/left/into_future" / f"{name}.pfm")
    flow = read_flo(split_dir / "flow/left/into_future" / f"{name}.flo")
    occluded = (read_occlusion(split_dir / "disparity_occlusions/left" / f"{name}.png")
                | read_occlusion(split_dir / "flow_occlusions/left/into_future" / f"{name}.png"))
    points, flows, pixels = [], [], []
    height, width = disparity.shape
    for v in range(height):
        for u in range(width):
            d1 = float(disparity[v, u])
            d2 = d1 + float(change[v, u])
            fu, fv = float(flow[v, u, 0]), float(flow[v, u, 1])
            if occluded[v, u] or not np.isfinite([d1, d2, fu, fv]).all():
                continue
            z1, z2 = -cam.focal / d1, -cam.focal / d2  # baseline 1, negative subset disparities
            if not (0 < z1 < max_depth and 0 < z2 < max_depth):
                continue
            cv1 = np.array([(u - cam.cx) * z1 / cam.focal, (v - cam.cy) * z1 / cam.focal, z1])
            cv2 = np.array([(u + fu - cam.cx) * z2 / cam.focal, (v + fv - cam.cy) * z2 / cam.focal, z2])
            hpl1, hpl2 = cv1 * [-1, -1, 1], cv2 * [-1, -1, 1]
            points.append(hpl1)
            flows.append(hpl2 - hpl1)
            pixels.append((v, u))
    return np.array(points), np.array(flows), np.array(pixels)


# --- units --------------------------------------------------------------------------------------

def test_relative_pose_maps_static_points_between_cameras():
    """inv(T2)·T1 by matrix inversion, against the closed form R2ᵀR1, R2ᵀ(t1 − t2), in BL and HPL."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        cams = []
        for _ in range(2):
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            cam = np.eye(4)
            cam[:3, :3] = q * np.sign(np.linalg.det(q))
            cam[:3, 3] = rng.normal(size=3) * 5
            cams.append(cam)
        p1_bl = np.append(rng.normal(size=3) * 10, 1.0)
        p2_bl = np.linalg.inv(cams[1]) @ cams[0] @ p1_bl
        np.testing.assert_allclose(relative_pose_bl(*cams) @ p1_bl, p2_bl, atol=1e-10)
        to_hpl = np.diag([-1.0, 1.0, -1.0, 1.0])  # x left, y up, z forward from BL's x right, y up, z back
        np.testing.assert_allclose(relative_pose_hpl(*cams) @ (to_hpl @ p1_bl), to_hpl @ p2_bl, atol=1e-10)


@pytest.mark.parametrize("text, codec, level, shuffle", [
    ("none", None, None, False), ("lzf+shuffle", "lzf", None, True), ("gzip", "gzip", 4, False),
    ("GZIP1+shuffle", "gzip", 1, True)])
def test_compression_names(text, codec, level, shuffle):
    compression = parse_compression(text)
    assert (compression.codec, compression.level, compression.shuffle) == (codec, level, shuffle)


@pytest.mark.parametrize("text", ["zstd", "gzip12", "gzip0", "lzf+fast"])
def test_compression_names_refused(text):
    with pytest.raises(ValueError, match="compression"):
        parse_compression(text)


# --- index, counts, poses ---------------------------------------------------------------------

@pytest.mark.parametrize("split", ["train", "val"])
def test_index_matches_the_trees_ranking(tree, split):
    root, truth = tree
    count, future = subset_future_indices(root / "subset" / split)
    index = build_subset_index(root / "camera_data", read_unused_files(root / "all_unused_files.txt"), split, future)
    expected = [(f.scene.name, f.frame) for (s, _), f in sorted(truth.frames.items()) if s == split]
    assert [(str(r.scene), r.frame) for r in index.frames] == expected
    assert len(index) == count
    assert sorted(future) == truth.indices(split, "into_future")
    if split == "train":
        assert str(index.frames[0]) == "TRAIN/A/0000 frame 6"


def test_index_with_longer_scenes_beside_the_fixture(tmp_path):
    """Scenes of 10 frames (6-15) are the regular span here; the fixture's 4-frame scenes keep theirs."""
    truth = render_flyingthings_tree(tmp_path, seed=1, size="small", extra_train_scenes=4)
    count, future = subset_future_indices(tmp_path / "subset/train")
    index = build_subset_index(tmp_path / "camera_data", read_unused_files(tmp_path / "all_unused_files.txt"),
                               "train", future)
    expected = [(f.scene.name, f.frame) for (s, _), f in sorted(truth.frames.items()) if s == "train"]
    assert [(str(r.scene), r.frame) for r in index.frames] == expected and len(index) == count == 11 + 40


def test_missing_first_camera_block_costs_a_pose_not_the_ranking(tree, tmp_path):
    root, truth = tree
    copy = tmp_path / "tree"
    shutil.copytree(root, copy)
    camera_file = copy / "camera_data/TRAIN/A/0000/camera_data.txt"
    frames = read_camera_data(camera_file)
    del frames[6]
    write_camera_data(camera_file, frames)
    plan = plan_split(copy / "subset", copy / "camera_data", read_unused_files(copy / "all_unused_files.txt"), "train")
    assert [t.index for t in plan.tasks] == [1, 2, 4, 5, 6, 7, 8]
    assert plan.skipped["no pose"] == 2  # pair 0 (frame 6 -> 7) and pair 9 (B/0000 lacks Frame 9)


def test_exact_pairing_writes_the_genuine_pairs_with_true_poses(tree, converted):
    root, truth = tree
    out, output = converted
    with PairStore(out / "train.h5") as store:
        assert store.ids == [f"{i:07d}" for i in truth.indices("train", "exact_pose")] == \
            ["0000000", "0000001", "0000002", "0000004", "0000005", "0000006", "0000007", "0000008"]
        for pid in store.ids:
            frame = truth.frames[("train", int(pid))]
            record = store[pid]
            np.testing.assert_allclose(record.pose, frame.exact_pose_hpl, atol=1e-6, rtol=0)
            assert record.source == frame.source
            assert record.image_size == (54, 96)
            np.testing.assert_array_equal(record.proj, SMALL.proj())
    with PairStore(out / "val.h5") as store:
        assert store.ids == ["0000000", "0000001"]
    assert "pairs skipped: no pose" in output  # index 9: TRAIN/B/0000 lacks Frame 9


def test_paper_pairing_reproduces_the_cross_scene_pose(tree, tmp_path):
    root, truth = tree
    result = run_cli(root, tmp_path, "--pose-pairing", "paper", "--split", "train")
    assert result.exit_code == 0, result.output
    assert truth.indices("train", "paper_wrong_pose") == [6]
    with PairStore(tmp_path / "train.h5") as store:
        assert store.ids == [f"{i:07d}" for i in truth.indices("train", "paper_pose")]
        for pid in store.ids:
            frame = truth.frames[("train", int(pid))]
            np.testing.assert_allclose(store[pid].pose, frame.paper_pose_hpl, atol=1e-6, rtol=0)
        wrong = store["0000006"]
        assert wrong.source == "TRAIN/A/0001 frame 8->9"  # the clouds are right, the pose is not
        assert wrong.attrs["pose_from"] == "TRAIN/A/0001 frame 8 -> TRAIN/B/0000 frame 6"
        assert np.abs(wrong.pose - truth.frames[("train", 6)].exact_pose_hpl).max() > 1e-2


def test_no_require_pose_writes_the_pair_without_pose(tree, tmp_path):
    root, truth = tree
    result = run_cli(root, tmp_path, "--no-require-pose", "--split", "train")
    assert result.exit_code == 0, result.output
    with PairStore(tmp_path / "train.h5") as store:
        assert store.ids == [f"{i:07d}" for i in truth.indices("train", "into_future")]
        assert store["0000009"].pose is None
        assert store["0000008"].pose is not None


# --- geometry -----------------------------------------------------------------------------------

def test_clouds_match_a_per_pixel_reference_and_static_points_follow_the_pose(tree, converted):
    root, truth = tree
    out, _ = converted
    checked_static = 0
    with PairStore(out / "train.h5") as store:
        for pid in ("0000000", "0000005", "0000008"):
            record = store[pid]
            pc1, flow, pixels = reference_backprojection(root / "subset/train", int(pid), SMALL, MAX_DEPTH)
            np.testing.assert_allclose(record.pc1, pc1, rtol=1e-6, atol=1e-5)
            np.testing.assert_allclose(record.flow, flow, rtol=1e-5, atol=1e-5)
            frame = truth.frames[("train", int(pid))]
            # Depth is the generator's ray-cast depth at each pixel.
            np.testing.assert_allclose(record.pc1[:, 2], frame.depth[pixels[:, 0], pixels[:, 1]], rtol=1e-5)
            static = frame.static[pixels[:, 0], pixels[:, 1]]
            p1 = record.pc1.astype(np.float64)
            moved = p1 @ record.pose[:3, :3].T + record.pose[:3, 3]
            residual = np.linalg.norm(p1 + record.flow - moved, axis=1)
            assert residual[static].max() < 1e-4
            assert residual[~static].max() > 1e-2  # the moving boxes do move
            checked_static += int(static.sum())
    assert checked_static > 1000


def test_non_finite_pixels_are_dropped(tree, converted):
    root, truth = tree
    out, _ = converted
    frame = truth.frames[("train", 0)]
    assert len(frame.nan_pixels) > 0
    with PairStore(out / "train.h5") as store:
        record = store["0000000"]
    assert np.isfinite(record.pc1).all() and np.isfinite(record.flow).all()
    _, _, pixels = reference_backprojection(root / "subset/train", 0, SMALL, MAX_DEPTH)
    nan = {tuple(p) for p in frame.nan_pixels}
    assert not nan & {tuple(p) for p in pixels}
    visible = ~(frame.disparity_occluded | frame.flow_occluded)
    assert record.attrs["non_finite_pixels"] == sum(bool(visible[v, u]) for v, u in nan) > 0


def test_depth_cut(tree, converted, tmp_path):
    root, truth = tree
    out, _ = converted
    with PairStore(out / "train.h5") as store:
        record = store["0000001"]
    assert (record.pc1[:, 2] < MAX_DEPTH).all() and ((record.pc1 + record.flow)[:, 2] < MAX_DEPTH).all()
    frame = truth.frames[("train", 1)]
    visible = ~(frame.disparity_occluded | frame.flow_occluded)
    assert (frame.depth[visible] > MAX_DEPTH).any()  # the tree has a region beyond the cut
    result = run_cli(root, tmp_path, "--max-depth", "20", "--split", "train", "--limit", "2")
    assert result.exit_code == 0, result.output
    with PairStore(tmp_path / "train.h5") as store:
        near = store["0000001"]
    reference, _, _ = reference_backprojection(root / "subset/train", 1, SMALL, 20.0)
    assert len(near.pc1) == len(reference) < len(record.pc1)
    assert (near.pc1[:, 2] < 20).all() and ((near.pc1 + near.flow)[:, 2] < 20).all()


def test_pose_check_prefers_the_chosen_convention(tree, converted):
    root, _ = tree
    out, _ = converted
    unused = read_unused_files(root / "all_unused_files.txt")
    plan = plan_split(root / "subset", root / "camera_data", unused, "train")
    result = check_poses(out / "train.h5", plan.index, "exact", pairs=8)
    chosen, *alternatives = result.conventions
    assert chosen.name.endswith("(chosen)")
    assert min(chosen.fractions) > 0.3
    assert all(max(alt.fractions) < 0.05 for alt in alternatives)
    assert result.max_rig_offset_error < 1e-9 and result.max_orthonormal_error < 1e-9


def test_pose_check_exposes_the_cross_scene_pair_of_paper_pairing(tree, tmp_path):
    root, _ = tree
    result = run_cli(root, tmp_path, "--pose-pairing", "paper", "--split", "train", "--check-poses", "8")
    assert result.exit_code == 0, result.output
    assert "checked pairs whose pose spans two scenes" in result.output
    unused = read_unused_files(root / "all_unused_files.txt")
    plan = plan_split(root / "subset", root / "camera_data", unused, "train", pairing="paper")
    check = check_poses(tmp_path / "train.h5", plan.index, "paper", pairs=8)
    assert check.cross_scene == ["0000006"]
    chosen = dict(zip(check.pairs, check.conventions[0].fractions))
    assert chosen.pop("0000006") < 0.05 and min(chosen.values()) > 0.3


# --- resume, shards --------------------------------------------------------------------------

def test_interrupted_run_resumes_to_identical_content(tree, converted, tmp_path):
    root, _ = tree
    out, _ = converted
    unused = read_unused_files(root / "all_unused_files.txt")
    plan = plan_split(root / "subset", root / "camera_data", unused, "train")
    settings = ConvertSettings(camera=SMALL, workers=2)
    source = source_attrs(root / "subset", root / "camera_data", root / "all_unused_files.txt")

    def interrupt_after_three(report):
        if report.written == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        convert_split(plan, tmp_path, settings, created_by="test", on_pair=interrupt_after_three, source=source)
    assert not (tmp_path / "train.h5").exists() and (tmp_path / "train.h5.partial").exists()
    assert not leftover_shared_memory()
    report = convert_split(plan, tmp_path, ConvertSettings(camera=SMALL, workers=0), created_by="test",
                           source=source)
    assert (report.resumed, report.written) == (3, 5)
    assert not (tmp_path / "train.h5.partial").exists()
    assert_same_content(file_content(tmp_path / "train.h5"), file_content(out / "train.h5"))


def test_shards_merge_into_the_single_run_file(tree, converted, tmp_path):
    root, _ = tree
    out, _ = converted
    for k in (1, 2):
        result = run_cli(root, tmp_path, "--split", "train", "--shard", f"{k}/2")
        assert result.exit_code == 0, result.output
    with PairStore(tmp_path / "train.shard-1-of-2.h5") as one, PairStore(tmp_path / "train.shard-2-of-2.h5") as two:
        assert not set(one.ids) & set(two.ids) and len(one.ids) + len(two.ids) == 8
    result = run_cli(root, tmp_path, "--split", "train")
    assert result.exit_code == 0, result.output
    assert "pairs taken from shard files" in result.output
    assert_same_content(file_content(tmp_path / "train.h5"), file_content(out / "train.h5"))


def test_compression_changes_the_bytes_not_the_content(tree, converted, tmp_path):
    import h5py

    root, _ = tree
    out, _ = converted
    result = run_cli(root, tmp_path, "--split", "train", "--compression", "lzf+shuffle")
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "train.h5") as f:
        assert f["pairs/0000000/pc1"].compression == "lzf" and f["pairs/0000000/pc1"].shuffle
    assert_same_content(file_content(tmp_path / "train.h5"), file_content(out / "train.h5"))
    bad = run_cli(root, tmp_path / "x", "--compression", "zstd")
    assert bad.exit_code == 2 and "Invalid value for '--compression'" in bad.output and "'zstd'" in bad.output
    assert not (tmp_path / "x").exists()


# --- bad input ---------------------------------------------------------------------------------

def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:-100])


def _bad_magic(path: Path) -> None:
    path.write_bytes(b"XXXX" + path.read_bytes()[4:])


def _resize(path: Path) -> None:
    write_pfm(path, np.full((27, 48), -5.0, dtype=np.float32))


def _positive(path: Path) -> None:
    write_pfm(path, -read_pfm(path))  # as the full dataset stores it


def _drop_last_unused_line(path: Path) -> None:
    # A/0001 frame 9 becomes "used": the ranking gains a frame the subset lacks.
    lines = [line for line in path.read_text().splitlines() if "A/0001" not in line]
    path.write_text("\n".join(lines) + "\n")


BAD_INPUTS = {
    "missing modality file": ("subset/train/flow/left/into_future/0000002.flo", Path.unlink, "file not found"),
    "truncated PFM": ("subset/train/disparity/left/0000004.pfm", _truncate, "truncated"),
    "corrupt .flo": ("subset/train/flow/left/into_future/0000001.flo", _bad_magic, "magic"),
    "truncated PNG": ("subset/train/flow_occlusions/left/into_future/0000005.png", _truncate, "truncated PNG"),
    "size mismatch": ("subset/train/disparity_change/left/into_future/0000007.pfm", _resize, "expected 54x96"),
    "positive disparities": ("subset/train/disparity/left/0000001.pfm", _positive, "most disparities are positive"),
    "camera_data.txt missing": ("camera_data/TRAIN/A/0000/camera_data.txt", Path.unlink, "file not found"),
    "malformed unused list": ("all_unused_files.txt",
                              lambda p: p.write_text(p.read_text() + "TRAIN/A/0001/left/frame9.png\n"), "line"),
    "ranking diverges": ("all_unused_files.txt", _drop_last_unused_line, "first divergence at subset index 0000007",
                         "subset/train"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_fails_with_one_line_and_no_output(tree, tmp_path, case):
    root, _ = tree
    copy = tmp_path / "tree"
    shutil.copytree(root, copy)
    relative, damage, words, *named = BAD_INPUTS[case]
    damage(copy / relative)
    named = copy / (named[0] if named else relative)
    out = tmp_path / "out"
    result = run_cli(copy, out, "--split", "train")
    assert result.exit_code == 1, result.output
    message = " ".join(result.output.split())  # rich may wrap the one line
    assert message.startswith("error:") and f"{named}:" in message and words in message, message
    assert not out.exists() or not list(out.iterdir())


def test_bad_input_in_a_worker_stops_the_run_cleanly(tree, tmp_path):
    root, _ = tree
    copy = tmp_path / "tree"
    shutil.copytree(root, copy)
    _truncate(copy / "subset/train/disparity/left/0000005.pfm")
    out = tmp_path / "out"
    result = run_cli(copy, out, "--split", "train", workers=2)
    assert result.exit_code == 1 and "0000005.pfm: truncated" in " ".join(result.output.split())
    assert not out.exists() and not leftover_shared_memory()  # the folder it made is gone too


def test_ranking_divergence_names_the_scene(tree, tmp_path):
    root, _ = tree
    copy = tmp_path / "tree"
    shutil.copytree(root, copy)
    _drop_last_unused_line(copy / "all_unused_files.txt")
    count, future = subset_future_indices(copy / "subset/train")
    unused = read_unused_files(copy / "all_unused_files.txt")
    with pytest.raises(DataFormatError, match=r"real train split has 21818 .*expected TRAIN/A/0001 frame 9"):
        plan_split(copy / "subset", copy / "camera_data", unused, "train")


def test_existing_output_needs_overwrite(tree, tmp_path):
    root, _ = tree
    assert run_cli(root, tmp_path, "--split", "val").exit_code == 0
    before = (tmp_path / "val.h5").read_bytes()
    result = run_cli(root, tmp_path, "--split", "val")
    assert result.exit_code == 1 and "output file exists" in result.output
    assert (tmp_path / "val.h5").read_bytes() == before
    assert run_cli(root, tmp_path, "--split", "val", "--overwrite").exit_code == 0


def test_overwrite_with_bad_input_in_a_later_split_keeps_every_earlier_file(tree, tmp_path):
    root, _ = tree
    copy = tmp_path / "tree"
    shutil.copytree(root, copy)
    out = tmp_path / "out"
    assert run_cli(copy, out).exit_code == 0
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir()}
    assert set(before) == {"train.h5", "val.h5"}
    val_disparity = sorted((copy / "subset/val/disparity/left").glob("*.pfm"))[0]
    _truncate(val_disparity)
    result = run_cli(copy, out, "--overwrite")  # train converts again, then val fails
    assert result.exit_code == 1 and f"{val_disparity}: truncated" in " ".join(result.output.split())
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir()} == before


@pytest.mark.parametrize("workers", [0, 2])
def test_skip_bad_lists_the_pair_and_writes_the_rest(tree, tmp_path, workers):
    """With workers the DataFormatError is raised in a worker process and crosses to the main one."""
    root, _ = tree
    copy = tmp_path / "tree"
    shutil.copytree(root, copy)
    _truncate(copy / "subset/train/disparity/left/0000004.pfm")
    result = run_cli(copy, tmp_path / "out", "--split", "train", "--skip-bad", workers=workers)
    assert result.exit_code == 0, result.output
    output = " ".join(result.output.split())
    assert "pairs skipped: bad input │ 1 │" in output
    assert "skipped (bad input): 0000004: " in output and "0000004.pfm: truncated" in output
    with PairStore(tmp_path / "out/train.h5") as store:
        assert store.ids == ["0000000", "0000001", "0000002", "0000005", "0000006", "0000007", "0000008"]


def test_interrupted_overwrite_puts_every_earlier_file_back(tree, tmp_path, monkeypatch):
    from egoflow.data_prep.store.writer import PairWriter

    root, _ = tree
    out = tmp_path / "out"
    assert run_cli(root, out).exit_code == 0
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir()}
    write = PairWriter.write

    def interrupted_in_val(self, record):
        if self.path.name == "val.h5":
            raise KeyboardInterrupt
        return write(self, record)

    monkeypatch.setattr(PairWriter, "write", interrupted_in_val)
    result = run_cli(root, out, "--overwrite")  # train is written anew, then Ctrl-C in val
    assert result.exit_code == 130
    assert "the earlier train.h5, val.h5" in " ".join(result.output.split())
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir()} == before


def test_resume_from_another_copy_of_the_subset_is_refused(tree, tmp_path, monkeypatch):
    from egoflow.data_prep.store.writer import PairWriter

    root, _ = tree
    copy, out = tmp_path / "copy", tmp_path / "out"
    shutil.copytree(root, copy)
    write = PairWriter.write

    def interrupted_at_third(self, record):
        if self.pairs_written == 2:
            raise KeyboardInterrupt
        return write(self, record)

    with monkeypatch.context() as patch:
        patch.setattr(PairWriter, "write", interrupted_at_third)
        assert run_cli(root, out, "--split", "train").exit_code == 130
    partial = out / "train.h5.partial"
    before = partial.read_bytes()
    for name, field in (("subset", "source_root"), ("camera_data", "camera_data")):
        args = [str(copy / "subset" if name == "subset" else root / "subset"), "--camera-data",
                str(copy / "camera_data" if name == "camera_data" else root / "camera_data")]
        result = CliRunner().invoke(app, ["prep", "flyingthings", *args, "--unused-files",
                                          str(root / "all_unused_files.txt"), "--out", str(out), "--preset",
                                          "flyingthings3d_small", "--workers", "0", "--split", "train"])
        assert result.exit_code == 1
        line = " ".join(result.output.split())
        assert f"{partial}: earlier run has {field}='{(root / name).resolve()}'" in line
        assert f"this run '{(copy / name).resolve()}'" in line
    assert partial.read_bytes() == before
    assert run_cli(root, out, "--split", "train").exit_code == 0  # the same inputs continue
