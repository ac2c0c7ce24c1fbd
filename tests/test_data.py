"""The training data pipeline: sampling, depth filter, augmentation with a consistent pose."""

import pytest
import torch

from egoflow.data.datamodule import PairDataModule
from egoflow.data.dataset import PairDataset, collate_pairs
from egoflow.data.config import AugmentSchema

from sampling import sampling


def test_samples_have_the_requested_size_and_respect_depth(tmp_path, write_pairs):
    ds = PairDataset([write_pairs(tmp_path / "a.h5")], sampling(num_points=128, max_depth=35.0), train=False)
    s = ds[0]
    assert s["pc1"].shape == s["pc2"].shape == s["flow"].shape == (128, 3)
    assert (s["pc1"][:, 2] < 35).all() and ((s["pc1"] + s["flow"])[:, 2] < 35).all() and (s["pc2"][:, 2] < 35).all()
    # eval sampling is reproducible
    torch.testing.assert_close(ds[0]["pc1"], s["pc1"])


def test_nonrigid_target_is_zero_on_static_points_even_after_augmentation(tmp_path, write_pairs):
    cfg = sampling(num_points=400, augment=AugmentSchema(jitter_sigma=0.0), keep_rigid=True)
    ds = PairDataset([write_pairs(tmp_path / "a.h5")], cfg, train=True)
    torch.manual_seed(3)
    s = ds[1]
    R, t = s["pose"][:3, :3], s["pose"][:3, 3]
    torch.testing.assert_close(R @ R.T, torch.eye(3), atol=1e-5, rtol=0)
    nonrigid = s["flow_nonrigid"].norm(dim=-1)
    moved = nonrigid > 1e-3
    assert moved.sum() <= 10  # only the perturbed points are non-rigid
    torch.testing.assert_close(s["pc1"] + s["flow"], s["pc1"] @ R.T + t + s["flow_nonrigid"], atol=1e-4, rtol=0)


def test_small_clouds_keep_every_point_in_evaluation_and_repeat_points_in_training(tmp_path, write_pairs):
    path = write_pairs(tmp_path / "a.h5", points=50)
    near = PairDataset([path], sampling(num_points=None), train=False)[0]["pc1"]
    s = PairDataset([path], sampling(num_points=128), train=False)[0]
    assert s["pc1"].shape == near.shape  # fewer than num_points: all of them, once (allow_less_points)
    torch.testing.assert_close(s["pc1"], near)
    train = PairDataset([path], sampling(num_points=128), train=True)[0]
    assert train["pc1"].shape == (128, 3)  # a batch needs equal sizes: every point once, then repeats
    assert torch.unique(train["pc1"], dim=0).shape[0] == near.shape[0]
    full = PairDataset([path], sampling(num_points=None, max_depth=100.0), train=False)[0]
    assert full["pc1"].shape == (50, 3)


def test_evaluation_samples_pc1_and_pc2_independently_and_reproducibly_by_seed(tmp_path, write_pairs):
    path = write_pairs(tmp_path / "a.h5", points=600)
    a = PairDataset([path], sampling(num_points=256, seed=0), train=False)[0]
    b = PairDataset([path], sampling(num_points=256, seed=0), train=False)[0]
    c = PairDataset([path], sampling(num_points=256, seed=1), train=False)[0]
    torch.testing.assert_close(a["pc1"], b["pc1"])
    torch.testing.assert_close(a["pc2"], b["pc2"])
    assert not torch.equal(a["pc1"], c["pc1"])
    # no correspondence: pc2 is not pc1 + flow point for point (the files store pc2 = pc1 + flow)
    assert (a["pc1"] + a["flow"] - a["pc2"]).norm(dim=-1).median() > 1e-3


def test_zero_jitter_clip_adds_no_jitter_and_a_positive_clip_bounds_it(tmp_path, write_pairs):
    from egoflow.data.augment import augment

    pc1 = torch.randn(500, 3)
    sample = {"pc1": pc1, "pc2": pc1 + 0.1, "flow": torch.full_like(pc1, 0.1), "pose": None}
    still = AugmentSchema(rotation_deg=0.0, shift=0.0, pc2_shift=0.0, jitter_sigma=0.01, jitter_clip=0.0)
    out = augment(sample, still, torch.Generator().manual_seed(0), keep_rigid=True)
    torch.testing.assert_close(out["pc1"], pc1, atol=0, rtol=0)
    torch.testing.assert_close(out["pc2"], pc1 + 0.1, atol=0, rtol=0)
    noisy = AugmentSchema(rotation_deg=0.0, shift=0.0, pc2_shift=0.0, jitter_sigma=0.01, jitter_clip=0.005)
    out = augment(sample, noisy, torch.Generator().manual_seed(0), keep_rigid=True)
    delta = (out["pc1"] - pc1).abs()
    assert 0.004 < delta.max() <= 0.005 + 1e-6  # clipped: sigma 0.01 would exceed 0.005 often


@pytest.mark.parametrize("mode", ["full", "hybrid", "self"])
@pytest.mark.parametrize("variant", ["decomposed", "total"])
def test_decomposed_models_are_never_scaled_total_models_are(mode, variant):
    from egoflow.training.config import validate_run_config
    from egoflow.training.run import sampling_configs

    config = validate_run_config({"train": {"mode": mode, "seed": 0}, "model": {"preset": "tiny", "variant": variant},
                                  "data": {"num_points": 64, "stride": 1, "eval_seed": 3}})
    train, evaluation = sampling_configs(config)
    assert train.keep_rigid == (variant == "decomposed")
    assert evaluation.seed == 3 and evaluation.augment is None


def test_augmentation_without_scaling_keeps_distances(tmp_path, write_pairs):
    from egoflow.data.augment import augment

    pc1 = torch.randn(300, 3)
    sample = {"pc1": pc1, "pc2": pc1.clone(), "flow": torch.zeros_like(pc1), "pose": torch.eye(4)}
    cfg = AugmentSchema(scale_low=0.5, scale_high=0.6)
    rigid = augment(sample, cfg, torch.Generator().manual_seed(1), keep_rigid=True)
    dist = lambda x: torch.cdist(x, x, compute_mode="donot_use_mm_for_euclid_dist")  # noqa: E731
    torch.testing.assert_close(dist(rigid["pc1"]), dist(pc1), atol=1e-4, rtol=0)
    scaled = augment(sample, cfg, torch.Generator().manual_seed(1), keep_rigid=False)
    assert dist(scaled["pc1"]).mean() < 0.7 * dist(pc1).mean()


def test_stride_and_collate(tmp_path, write_pairs):
    path = write_pairs(tmp_path / "a.h5", pairs=5)
    ds = PairDataset([path], sampling(num_points=64, stride=2), train=False)
    assert [pid for _, pid in ds.index] == ["0000000", "0000002", "0000004"]
    batch = collate_pairs([ds[0], ds[1]])
    assert batch["pc1"].shape == (2, 64, 3) and batch["pair_id"] == ["0000000", "0000002"]


def test_pairs_without_pose_are_marked(tmp_path, write_pairs):
    ds = PairDataset([write_pairs(tmp_path / "a.h5", with_pose=False)], sampling(num_points=32), train=False)
    s = ds[0]
    assert not bool(s["has_pose"])


def test_datamodule_loaders(tmp_path, write_pairs):
    path = write_pairs(tmp_path / "a.h5", pairs=4)
    dm = PairDataModule(train=[path], val=[path], train_sampling=sampling(num_points=64),
                        eval_sampling=sampling(num_points=64), batch_size=2, eval_batch_size=1, num_workers=0)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["pc1"].shape == (2, 64, 3)
    assert len(list(dm.val_dataloader())) == 4


def test_empty_after_depth_filter_is_a_clear_error(tmp_path, write_pairs):
    ds = PairDataset([write_pairs(tmp_path / "a.h5")], sampling(num_points=32, max_depth=0.5), train=False)
    with pytest.raises(ValueError, match="nearer than"):
        ds[0]
