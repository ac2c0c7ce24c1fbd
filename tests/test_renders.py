"""What a user looks at after `egoflow test`: the qualitative renders, framed by the bulk of the cloud."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egoflow.evaluation.harness import plot_qualitative, robust_limits


def _scene_and_far_wall(rng, near=950, far=50):
    """A scene within 3 m and a few points of a wall 25 m away (the demo's pair 0)."""
    scene = rng.uniform(0.0, 3.0, size=(near, 3))
    wall = np.column_stack([rng.uniform(-11, 11, far), rng.uniform(-2, 2, far), np.full(far, 25.0)])
    return np.concatenate([scene, wall])


def test_limits_hold_the_bulk_and_leave_far_outliers_out():
    cloud = _scene_and_far_wall(np.random.default_rng(0))
    limits = robust_limits(cloud)
    assert limits.shape == (3, 2)
    assert (limits[:, 0] <= 0.3).all() and (limits[:, 0] >= -0.8).all()  # a small margin below the bulk
    assert (limits[:, 1] >= 2.7).all() and (limits[:, 1] <= 3.8).all()   # and above it, not out to 25 m
    inside = ((cloud >= limits[:, 0]) & (cloud <= limits[:, 1])).all(axis=1)
    assert inside[:950].mean() > 0.85 and not inside[950:].any()


def test_limits_follow_the_bulk_wherever_it_lies():
    rng = np.random.default_rng(1)
    # Outliers on both sides, and a bulk far from the origin (most of a cloud on a far wall is the bulk).
    bulk = rng.normal([40.0, -7.0], [1.0, 0.2], size=(900, 2))
    outliers = np.concatenate([rng.uniform(-200, -100, (50, 2)), rng.uniform(100, 300, (50, 2))])
    (x0, x1), (y0, y1) = robust_limits(np.concatenate([outliers[:50], bulk, outliers[50:]]))
    assert 35 < x0 < 38.5 < 41.5 < x1 < 45 and -8 < y0 < -7.2 < -6.8 < y1 < -6
    assert robust_limits(np.concatenate([bulk, outliers]))[0, 0] == pytest.approx(x0)  # order does not matter


def test_limits_of_degenerate_clouds_are_a_usable_frame():
    flat = np.column_stack([np.linspace(0, 1, 100), np.full(100, 2.0)])
    (x0, x1), (y0, y1) = robust_limits(flat, least=0.5)
    assert x1 - x0 > 0.9 and y1 - y0 == pytest.approx(0.5) and y0 < 2.0 < y1
    with_nan = np.concatenate([flat, [[np.nan, 0.0], [np.inf, 1e9]]])
    np.testing.assert_allclose(robust_limits(with_nan), robust_limits(flat))
    assert np.isfinite(robust_limits(np.full((0, 2), np.nan))).all()


def test_a_render_is_written_and_framed_by_the_bulk(tmp_path):
    import matplotlib.image

    rng = np.random.default_rng(2)
    pc1 = torch.from_numpy(_scene_and_far_wall(rng, 480, 32).astype(np.float32)) + torch.tensor([0.0, 0.0, 2.0])
    flow_gt = torch.full_like(pc1, 0.1)
    flow_pred = flow_gt.clone()
    flow_pred[::2] += 1.0  # half missed (red), half accurate (green)
    path = tmp_path / "render_0000000.png"
    plot_qualitative(pc1, flow_pred, flow_gt, path, title="K=5: pair 0000000")
    image = matplotlib.image.imread(path)[..., :3]
    assert image.shape[0] > 300 and image.shape[1] > 600

    def share(rgb):  # pixels of one of matplotlib's tab colours
        return (np.abs(image - np.array(rgb) / 255).max(axis=-1) < 0.08).mean()

    blue, green, red = share((31, 119, 180)), share((44, 160, 44)), share((214, 39, 40))
    # The scene fills its frames: at 512 points a dot-sized scene would cover a few hundred pixels.
    assert blue > 0.005 and green > 0.002 and red > 0.002
