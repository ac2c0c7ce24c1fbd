"""Metric code against the reference's evaluation on golden/metrics.npz."""

import numpy as np
import pytest
import torch

from egoflow import metrics
from tests.conftest import load_golden

FT3D_PROJ = torch.tensor([[1050.0, 0.0, 479.5, 0.0], [0.0, 1050.0, 269.5, 0.0], [0.0, 0.0, 1.0, 0.0]],
                         dtype=torch.float64)


def _cases(golden):
    return sorted({k.split("/")[0] for k in golden if k.startswith("case")})


def test_metrics_3d_and_2d_cases():
    golden = load_golden("metrics.npz")
    cases = _cases(golden)
    assert cases, "metrics.npz has no case*/ entries"
    for case in cases:
        g = {k.split("/", 1)[1]: torch.from_numpy(v) for k, v in golden.items() if k.startswith(case + "/")}
        m3 = metrics.scene_flow_3d(g["sf_pred"], g["sf_gt"])
        assert m3["EPE3D"].item() == pytest.approx(float(g["EPE3D"]), rel=1e-6)
        assert m3["Acc3D_strict"].item() == pytest.approx(float(g["acc3d_strict"]), abs=1e-12)
        assert m3["Acc3D_relax"].item() == pytest.approx(float(g["acc3d_relax"]), abs=1e-12)
        assert m3["Outliers3D"].item() == pytest.approx(float(g["outlier"]), abs=1e-12)
        torch.testing.assert_close(torch.linalg.vector_norm(g["sf_gt"] - g["sf_pred"], dim=-1), g["l2_norm"])

        # The reference projects predicted_pc2 = pc1 + sf_pred; our optical_flow does the same from pc1 and a flow.
        flow_pred = metrics.optical_flow(g["pc1"], g["sf_pred"], FT3D_PROJ)
        flow_gt = metrics.optical_flow(g["pc1"], g["sf_gt"], FT3D_PROJ)
        torch.testing.assert_close(flow_pred, g["flow_pred"], rtol=1e-4, atol=2e-3)
        torch.testing.assert_close(flow_gt, g["flow_gt"], rtol=1e-4, atol=2e-3)
        m2 = metrics.optical_flow_2d(g["flow_pred"], g["flow_gt"])
        assert m2["EPE2D"].item() == pytest.approx(float(g["EPE2D"]), rel=1e-6)
        assert m2["Acc2D"].item() == pytest.approx(float(g["acc2d"]), abs=1e-12)
        ours = metrics.optical_flow_2d(flow_pred, flow_gt)
        assert ours["EPE2D"].item() == pytest.approx(float(g["EPE2D"]), rel=1e-4)


def test_metrics_rotation_and_translation():
    golden = load_golden("metrics.npz")
    r_pred = metrics.euler_sxyz_to_rotmat(torch.from_numpy(golden["rot/euler_pred"]).double())
    r_gt = metrics.euler_sxyz_to_rotmat(torch.from_numpy(golden["rot/euler_gt"]).double())
    np.testing.assert_allclose(metrics.rotation_error_deg(r_pred, r_gt).numpy(), golden["rot/rot_err_deg"],
                               rtol=1e-6, atol=1e-6)
    same = metrics.euler_sxyz_to_rotmat(torch.from_numpy(golden["rot/identical_euler"]).double())
    assert metrics.rotation_error_deg(same, same).item() == pytest.approx(float(golden["rot/identical_rot_err_deg"]),
                                                                          abs=1e-5)
    t_err = metrics.translation_error(torch.from_numpy(golden["trans/t_pred"]), torch.from_numpy(golden["trans/t_gt"]))
    np.testing.assert_allclose(t_err.numpy(), golden["trans/t_err"], rtol=1e-6)


def test_metrics_accumulator_means_over_pairs():
    acc = metrics.MetricAccumulator()
    acc.add({"EPE3D": 1.0, "ROE": 2.0})
    acc.add({"EPE3D": 3.0})
    assert acc.means() == {"EPE3D": 2.0, "ROE": 2.0}
    with pytest.raises(ValueError, match="EPE3D"):
        acc.add({"EPE3D": float("nan")})
