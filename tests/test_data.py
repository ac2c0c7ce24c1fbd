"""The training data pipeline: sampling, depth filter, augmentation with a consistent pose."""

import math

import numpy as np
import pytest
import torch

from data_prep.store import PairRecord, PairWriter
from egoflow.data import PairDataModule, PairDataset, collate_pairs
from egoflow.data.augment import AugmentConfig
from egoflow.data.dataset import SamplingConfig

PROJ = np.array([[100.0, 0, 50, 0], [0, 100.0, 30, 0], [0, 0, 1, 0]])


def _pose(yaw_deg: float, t) -> np.ndarray:
    a = math.radians(yaw_deg)
    pose = np.eye(4)
    pose[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    pose[:3, 3] = t
    return pose


def _write(path, pairs=3, points=500, seed=0, with_pose=True):
    rng = np.random.default_rng(seed)
    with PairWriter(path, dataset="synthetic", split="train", created_by="test") as writer:
        for i in range(pairs):
            pc1 = rng.uniform([-5, -2, 1], [5, 2, 40], size=(points, 3)).astype(np.float32)
            pose = _pose(2.0 + i, [0.1, 0.0, -0.5])
            flow = (pc1 @ pose[:3, :3].T + pose[:3, 3] - pc1).astype(np.float32)
            flow[:10] += 0.5  # a few non-rigid points
            writer.write(PairRecord(pair_id=f"{i:07d}", pc1=pc1, flow=flow, source=f"pair {i}", proj=PROJ,
                                    image_size=(60, 100), pose=pose if with_pose else None))
    return path


def test_samples_have_the_requested_size_and_respect_depth(tmp_path):
    ds = PairDataset([_write(tmp_path / "a.h5")], SamplingConfig(num_points=128, max_depth=35.0), train=False)
    s = ds[0]
    assert s["pc1"].shape == s["pc2"].shape == s["flow"].shape == (128, 3)
    assert (s["pc1"][:, 2] < 35).all() and ((s["pc1"] + s["flow"])[:, 2] < 35).all() and (s["pc2"][:, 2] < 35).all()
    # eval sampling is reproducible
    torch.testing.assert_close(ds[0]["pc1"], s["pc1"])


def test_nonrigid_target_is_zero_on_static_points_even_after_augmentation(tmp_path):
    cfg = SamplingConfig(num_points=400, augment=AugmentConfig(jitter_sigma=0.0), keep_rigid=True)
    ds = PairDataset([_write(tmp_path / "a.h5")], cfg, train=True)
    torch.manual_seed(3)
    s = ds[1]
    R, t = s["pose"][:3, :3], s["pose"][:3, 3]
    torch.testing.assert_close(R @ R.T, torch.eye(3), atol=1e-5, rtol=0)
    nonrigid = s["flow_nonrigid"].norm(dim=-1)
    moved = nonrigid > 1e-3
    assert moved.sum() <= 10  # only the perturbed points are non-rigid
    torch.testing.assert_close(s["pc1"] + s["flow"], s["pc1"] @ R.T + t + s["flow_nonrigid"], atol=1e-4, rtol=0)


def test_small_pairs_are_sampled_with_replacement_and_none_keeps_all(tmp_path):
    path = _write(tmp_path / "a.h5", points=50)
    s = PairDataset([path], SamplingConfig(num_points=128), train=False)[0]
    assert s["pc1"].shape == (128, 3)
    full = PairDataset([path], SamplingConfig(num_points=None, max_depth=100.0), train=False)[0]
    assert full["pc1"].shape == (50, 3)


def test_stride_and_collate(tmp_path):
    path = _write(tmp_path / "a.h5", pairs=5)
    ds = PairDataset([path], SamplingConfig(num_points=64, stride=2), train=False)
    assert [pid for _, pid in ds.index] == ["0000000", "0000002", "0000004"]
    batch = collate_pairs([ds[0], ds[1]])
    assert batch["pc1"].shape == (2, 64, 3) and batch["pair_id"] == ["0000000", "0000002"]


def test_pairs_without_pose_are_marked(tmp_path):
    ds = PairDataset([_write(tmp_path / "a.h5", with_pose=False)], SamplingConfig(num_points=32), train=False)
    s = ds[0]
    assert not bool(s["has_pose"])


def test_datamodule_loaders(tmp_path):
    path = _write(tmp_path / "a.h5", pairs=4)
    dm = PairDataModule(train=[path], val=[path], train_sampling=SamplingConfig(num_points=64),
                        eval_sampling=SamplingConfig(num_points=64), batch_size=2)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["pc1"].shape == (2, 64, 3)
    assert len(list(dm.val_dataloader())) == 4


def test_empty_after_depth_filter_is_a_clear_error(tmp_path):
    ds = PairDataset([_write(tmp_path / "a.h5")], SamplingConfig(num_points=32, max_depth=0.5), train=False)
    with pytest.raises(ValueError, match="nearer than"):
        ds[0]
