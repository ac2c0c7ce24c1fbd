"""HDF5 pair store: round trips (our writer <-> raw h5py following docs/DESIGN.md), refusals, resume, pickling."""

from __future__ import annotations

import multiprocessing
import pickle

import h5py
import numpy as np
import pytest

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.store.check import check_store
from egoflow.data_prep.store.compression import DEFAULT_COMPRESSION, NO_COMPRESSION
from egoflow.data_prep.store.reader import PairStore
from egoflow.data_prep.store.schema import SCHEMA, SCHEMA_VERSION, PairRecord
from egoflow.data_prep.store.writer import PairWriter, partial_path

WRITER = dict(dataset="synthetic", split="train", created_by="egoflow 0.1.0 pytest")


def rotation_z(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def make_record(index: int, *, pc2=False, pose=False, masks=False, attrs=False) -> PairRecord:
    """A deterministic pair: every field derived from `index`, so a re-made record equals the stored one."""
    rng = np.random.default_rng(index)
    n = 50 + 7 * index
    record = PairRecord(
        pair_id=f"{index:07d}",
        pc1=rng.normal(size=(n, 3)).astype(np.float32),
        flow=rng.normal(size=(n, 3)).astype(np.float32),
        source=f"TRAIN/A/{index:04d} frame 6->7",
        proj=rng.normal(size=(3, 4)),
        image_size=(540, 960),
    )
    if pc2:
        record.pc2 = rng.normal(size=(n + 11, 3)).astype(np.float32)
    if pose:
        record.pose = np.eye(4)
        record.pose[:3, :3] = rotation_z(5.0 * index)
        record.pose[:3, 3] = [0.0, 0.0, -float(index)]
    if masks:
        record.masks = {"static": rng.random(n) < 0.7, "ground": rng.random(n) < 0.2}
    if attrs:
        record.attrs = {"pose_inlier_fraction": 0.875, "pose_rms_m": 0.0125, "iterations": 3, "method": "kabsch"}
    return record


def assert_same(a: PairRecord, b: PairRecord) -> None:
    assert a.pair_id == b.pair_id and a.source == b.source and a.image_size == b.image_size
    for name in ("pc1", "flow", "pc2", "pose", "proj"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert a.masks.keys() == b.masks.keys()
    for name in a.masks:
        assert a.masks[name].dtype == np.bool_ and np.array_equal(a.masks[name], b.masks[name])
    assert a.attrs == b.attrs


OPTIONAL_FIELDS = [dict(), dict(pc2=True), dict(pose=True), dict(masks=True), dict(attrs=True),
                   dict(pc2=True, pose=True, masks=True, attrs=True)]


@pytest.mark.parametrize("fields", OPTIONAL_FIELDS, ids=lambda f: "+".join(f) or "required-only")
@pytest.mark.parametrize("compression", [DEFAULT_COMPRESSION, NO_COMPRESSION], ids=["default", "none"])
def test_round_trip_every_field(tmp_path, fields, compression):
    path = tmp_path / "train.h5"
    records = [make_record(i, **fields) for i in range(3)]
    with PairWriter(path, **WRITER, compression=compression, max_depth=35.0) as writer:
        for record in records:
            writer.write(record)
    assert writer.pairs_written == 3 and writer.bytes_written > 0
    assert path.is_file() and not partial_path(path).exists()
    with PairStore(path) as store:
        assert store.ids == [r.pair_id for r in records] and len(store) == 3 and list(store) == store.ids
        assert store.attrs["schema"] == SCHEMA and store.attrs["schema_version"] == SCHEMA_VERSION
        assert store.attrs["dataset"] == "synthetic" and store.attrs["split"] == "train"
        assert store.attrs["frame"] == "hpl" and store.attrs["created_by"] == WRITER["created_by"]
        assert store.attrs["max_depth"] == 35.0
        for record in records:
            assert_same(store[record.pair_id], record)
        assert_same(store[2], records[2])
        with pytest.raises(KeyError):
            store["9999999"]
    assert check_store(path).problems == []


def test_layout_matches_design_read_with_plain_h5py(tmp_path):
    """Our writer's file, read without our reader, has exactly the docs/DESIGN.md layout."""
    path = tmp_path / "t.h5"
    record = make_record(4, pose=True, masks=True)
    with PairWriter(path, **WRITER) as writer:
        writer.write(record)
    with h5py.File(path, "r") as f:
        assert f.attrs["schema"] == "egoflow.pairs" and f.attrs["schema_version"] == 1
        assert list(f.keys()) == ["pairs"] and list(f["pairs"].keys()) == ["0000004"]
        group = f["pairs/0000004"]
        assert sorted(group.keys()) == ["flow", "ground", "pc1", "pose", "static"]
        assert group["pc1"].dtype == np.float32 and group["pc1"].shape == record.pc1.shape
        assert group["pose"].dtype == np.float64 and np.array_equal(group["pose"][()], record.pose)
        assert group["pc1"].compression == "gzip" and group["pc1"].shuffle
        assert np.array_equal(group["flow"][()], record.flow)
        assert group.attrs["source"] == record.source
        assert np.array_equal(group.attrs["proj"], record.proj)
        assert tuple(group.attrs["image_size"]) == (540, 960)


def write_by_hand(path, *, schema=SCHEMA, version=SCHEMA_VERSION):
    """A file written straight from docs/DESIGN.md with plain h5py (the independent writer)."""
    record = make_record(2, pc2=True)
    with h5py.File(path, "w") as f:
        f.attrs.update(schema=schema, schema_version=version, dataset="kitti", split="training", frame="hpl",
                       created_by="by hand")
        group = f.create_group("pairs/000002")
        group["pc1"], group["flow"], group["pc2"] = record.pc1, record.flow, record.pc2
        group["static"] = np.arange(len(record.pc1)) % 3 == 0
        group.attrs["source"], group.attrs["proj"], group.attrs["image_size"] = "000002", record.proj, [375, 1242]
    return record


def test_reads_a_file_written_by_plain_h5py(tmp_path):
    path = tmp_path / "training.h5"
    expected = write_by_hand(path)
    got = PairStore(path)["000002"]
    assert np.array_equal(got.pc1, expected.pc1) and np.array_equal(got.pc2, expected.pc2)
    assert np.array_equal(got.second_cloud, expected.pc2) and got.pose is None
    assert got.image_size == (375, 1242) and got.source == "000002"
    assert np.array_equal(got.masks["static"], np.arange(len(expected.pc1)) % 3 == 0)
    assert check_store(path).problems == []


@pytest.mark.parametrize("schema, version, words", [("other.thing", 1, "schema is 'other.thing'"),
                                                    (SCHEMA, 2, "schema_version is 2")])
def test_reader_refuses_unknown_schema_or_version(tmp_path, schema, version, words):
    path = tmp_path / "x.h5"
    write_by_hand(path, schema=schema, version=version)
    with pytest.raises(DataFormatError) as err:
        PairStore(path)
    assert str(err.value).startswith(str(path)) and words in str(err.value) and "\n" not in str(err.value)


def test_reader_refuses_missing_and_non_hdf5_files(tmp_path):
    with pytest.raises(DataFormatError, match="no such file"):
        PairStore(tmp_path / "absent.h5")
    (tmp_path / "junk.h5").write_text("not hdf5")
    with pytest.raises(DataFormatError, match="not a readable HDF5 file"):
        PairStore(tmp_path / "junk.h5")


def test_second_cloud_defaults_to_pc1_plus_flow():
    record = make_record(1)
    assert np.array_equal(record.second_cloud, record.pc1 + record.flow)


def test_float64_points_are_stored_as_float32(tmp_path):
    record = make_record(0)
    given = PairRecord(record.pair_id, record.pc1.astype(np.float64), record.flow.astype(np.float64),
                       record.source, record.proj.astype(np.float32).astype(np.float64), record.image_size)
    with PairWriter(tmp_path / "t.h5", **WRITER) as writer:
        writer.write(given)
    got = PairStore(tmp_path / "t.h5")[0]
    assert got.pc1.dtype == np.float32 and np.array_equal(got.pc1, record.pc1)


def bad(change):
    """Pair 3 (71 points, pose, masks) with one defect."""
    record = make_record(3, pose=True, masks=True)
    change(record)
    return record


def _nan(r):
    r.pc1[5, 1] = np.nan


def _short_flow(r):
    r.flow = r.flow[:-1]


def _int_cloud(r):
    r.pc1 = np.ones((4, 3), np.int32)


def _scaled_pose(r):
    r.pose[:3, :3] *= 1.01


def _mirror_pose(r):
    r.pose[:3, 0] *= -1


def _int_mask(r):
    r.masks["static"] = r.masks["static"].astype(np.uint8)


def _short_mask(r):
    r.masks["ground"] = r.masks["ground"][1:]


def _flat_proj(r):
    r.proj = np.eye(3)


def _slash_id(r):
    r.pair_id = "a/b"


@pytest.mark.parametrize("change, words", [
    (_nan, "pc1 has 1 non-finite row"), (_short_flow, "flow has 70 rows, expected 71"),
    (_int_cloud, "pc1 has dtype int32"), (_scaled_pose, "not orthonormal"), (_mirror_pose, "det -1"),
    (_int_mask, "mask 'static' has dtype uint8"), (_short_mask, "mask 'ground' has shape (70,)"),
    (_flat_proj, "proj has shape (3, 3)"), (_slash_id, "pair id 'a/b'"),
])
def test_writer_refuses_bad_records_and_writes_nothing(tmp_path, change, words):
    path = tmp_path / "t.h5"
    with PairWriter(path, **WRITER) as writer:
        writer.write(make_record(1))
        with pytest.raises(ValueError) as err:
            writer.write(bad(change))
        assert words in str(err.value) and str(path) in str(err.value)
    assert writer.pairs_written == 1
    assert PairStore(path).ids == ["0000001"] and check_store(path).problems == []


def test_writing_a_pair_twice_is_an_error(tmp_path):
    with PairWriter(tmp_path / "t.h5", **WRITER) as writer:
        writer.write(make_record(1))
        with pytest.raises(ValueError, match="written twice"):
            writer.write(make_record(1))


def run_conversion(path, ids, *, fail_after=None, **options):
    """What a converter does: skip finished pairs, write the others; optionally crash part-way."""
    with PairWriter(path, **WRITER, **options) as writer:
        for count, index in enumerate(ids):
            if fail_after is not None and count == fail_after:
                raise KeyboardInterrupt
            if make_record(index).pair_id in writer:
                continue
            writer.write(make_record(index, pose=True))
    return writer


def test_interrupted_writer_leaves_only_the_partial_file_and_a_rerun_resumes(tmp_path):
    path = tmp_path / "train.h5"
    with pytest.raises(KeyboardInterrupt):
        run_conversion(path, range(6), fail_after=3)
    assert not path.exists() and partial_path(path).exists()
    # A crash inside a pair leaves a half-written group behind; the resume must drop it.
    with h5py.File(partial_path(path), "a") as f:
        f.create_dataset("incomplete/0000003/pc1", data=np.zeros((2, 3), np.float32))
    writer = run_conversion(path, range(6))
    assert writer.pairs_skipped_existing == 3 and writer.pairs_written == 3
    assert path.exists() and not partial_path(path).exists()
    store = PairStore(path)
    assert store.ids == [f"{i:07d}" for i in range(6)]
    for i in range(6):
        assert_same(store[i], make_record(i, pose=True))
    with h5py.File(path, "r") as f:
        assert "incomplete" not in f
    assert check_store(path).problems == []


def test_error_inside_the_with_block_produces_no_final_file(tmp_path):
    path = tmp_path / "val.h5"
    with pytest.raises(ValueError):
        with PairWriter(path, **WRITER) as writer:
            writer.write(make_record(0))
            writer.write(bad(_nan))
    assert not path.exists() and partial_path(path).exists()


def test_rerun_on_a_finished_file_adds_missing_pairs_only(tmp_path):
    path = tmp_path / "train.h5"
    run_conversion(path, [0, 1])
    with PairWriter(path, dataset="synthetic", split="train", created_by="second run") as writer:
        for index in (0, 1, 2):
            writer.write(make_record(index, pose=True))
    assert writer.pairs_skipped_existing == 2 and writer.pairs_written == 1
    store = PairStore(path)
    assert store.ids == ["0000000", "0000001", "0000002"]
    assert store.attrs["created_by"].startswith("second run") and WRITER["created_by"] in store.attrs["created_by"]
    assert check_store(path).problems == []


def test_rerun_with_other_settings_is_refused_and_keeps_the_finished_file(tmp_path):
    path = tmp_path / "train.h5"
    run_conversion(path, [0, 1], max_depth=35.0)
    with pytest.raises(DataFormatError, match="max_depth=35.0, this run 30.0"):
        PairWriter(path, **WRITER, max_depth=30.0)
    assert path.exists() and not partial_path(path).exists() and len(PairStore(path)) == 2


def test_overwrite_starts_afresh(tmp_path):
    path = tmp_path / "train.h5"
    run_conversion(path, [0, 1, 2], max_depth=35.0)
    with pytest.raises(KeyboardInterrupt):
        run_conversion(path, [5, 6], fail_after=1, max_depth=35.0)   # final moved to .partial, now 4 pairs
    writer = run_conversion(path, [7], overwrite=True, max_depth=30.0)
    assert writer.pairs_skipped_existing == 0
    assert PairStore(path).ids == ["0000007"] and PairStore(path).attrs["max_depth"] == 30.0
    assert not partial_path(path).exists()


def test_final_and_partial_both_present_is_refused(tmp_path):
    path = tmp_path / "train.h5"
    run_conversion(path, [0])
    with pytest.raises(KeyboardInterrupt):
        run_conversion(tmp_path / "other.h5", [1], fail_after=0)
    partial_path(tmp_path / "other.h5").rename(partial_path(path))
    with pytest.raises(DataFormatError, match="both it and train.h5.partial exist"):
        PairWriter(path, **WRITER)


def test_pair_store_pickles_without_its_handle(tmp_path):
    path = tmp_path / "t.h5"
    run_conversion(path, [0, 1])
    store = PairStore(path)
    first = store[0]  # the handle is open now
    copy = pickle.loads(pickle.dumps(store))
    assert copy._file is None and copy.ids == store.ids
    assert_same(copy[0], first)
    assert_same(copy["0000001"], make_record(1, pose=True))


_forked_store = None


def _read_in_child(queue):
    queue.put(float(_forked_store[1].pc1.sum()))


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
def test_forked_worker_opens_its_own_handle(tmp_path):
    global _forked_store
    path = tmp_path / "t.h5"
    run_conversion(path, [0, 1])
    _forked_store = PairStore(path)
    _forked_store[0]  # parent holds an open handle when it forks
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_read_in_child, args=(queue,))
    child.start()
    child.join(30)
    assert child.exitcode == 0
    assert queue.get(timeout=5) == float(make_record(1).pc1.sum())
    assert_same(_forked_store[1], make_record(1, pose=True))


def test_check_store_pose_and_point_statistics(tmp_path):
    path = tmp_path / "t.h5"
    run_conversion(path, [1, 2, 3])  # rotations 5, 10, 15 degrees about z; |t| = 1, 2, 3; N = 57, 64, 71
    report = check_store(path)
    assert report.ok and report.pairs == 3
    assert (report.points.min, report.points.median, report.points.max) == (57, 64, 71)
    assert report.rotation_deg.count == 3
    assert np.allclose([report.rotation_deg.min, report.rotation_deg.median, report.rotation_deg.max], [5, 10, 15])
    assert np.allclose([report.translation.min, report.translation.median, report.translation.max], [1, 2, 3])


def test_unlabelled_pairs_store_pc2_without_flow(tmp_path):
    """Self-supervised data (e.g. a new sequence without ground truth): pc1 and pc2, no flow, no pose."""
    record = make_record(3, pc2=True)
    record.flow = None
    path = tmp_path / "unlabelled.h5"
    with PairWriter(path, **WRITER) as writer:
        writer.write(record)
    with PairStore(path) as store:
        back = store[record.pair_id]
    assert_same(record, back)
    assert not back.labelled and check_store(path).ok


def test_a_pair_needs_flow_or_pc2(tmp_path):
    record = make_record(4)
    record.flow = None
    path = tmp_path / "neither.h5"
    with pytest.raises(ValueError, match="flow"):
        with PairWriter(path, **WRITER) as writer:
            writer.write(record)
    assert not path.exists()
