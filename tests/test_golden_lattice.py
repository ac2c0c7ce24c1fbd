"""The lattice against the reference generator's output (golden ``lattice.npz``).

Sizes, counts and the scale table all come from the file, so any golden directory in
the documented format works (EGOFLOW_GOLDEN_DIR). Layout: golden arrays are
channels-first / tap-first, ours channels-last; indices compare exactly because both
number vertices in first-occurrence order.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egoflow.lattice import ScaleTable, build_lattice, elevate, elevation_matrix, enclosing_simplex, expected_std
from egoflow.lattice import neighbor_offsets
from egoflow.lattice.simplex import reference_next_points
from tests.conftest import load_golden

FLOAT_ATOL = 1e-6  # golden README: lattice floats bitwise or <= 1e-6


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    # Results do not depend on the thread count; on the shared 2-core CI machine one
    # thread avoids waiting for a busy second core at every small op.
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)


@pytest.fixture(scope="module")
def golden() -> dict:
    return load_golden("lattice.npz")


def _num_scales(g: dict) -> int:
    return sum(1 for key in g if key.endswith("_pc1_hash_cnt"))


def _scales(g: dict) -> ScaleTable:
    return ScaleTable.from_rows(g["scales_filter_map"][: _num_scales(g)].tolist())


def _clouds(g: dict) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(g["pc1"]).t()[None], torch.from_numpy(g["pc2"]).t()[None]


def _vertex_keys(g: dict, s: int, c: str) -> np.ndarray:
    """(H, d+1) key of each golden vertex, in hash order, from the per-point keys and offsets."""
    keys, offsets = g[f"s{s}_{c}_keys"], g[f"s{s}_{c}_lattice_offset"]
    table = np.zeros((int(g[f"s{s}_{c}_hash_cnt"]), keys.shape[0]), dtype=np.int64)
    table[offsets.reshape(-1)] = keys.transpose(2, 1, 0).reshape(-1, keys.shape[0])
    return table


@pytest.fixture(scope="module")
def pyramids(golden) -> dict:
    pc1, pc2 = _clouds(golden)
    return {mode: build_lattice(pc1, pc2, _scales(golden), mode=mode) for mode in ("exact", "reference")}


def _check_cloud(g: dict, s: int, c: str, cloud) -> None:
    where = f"scale {s} {c}"
    assert cloud.num_vertices == int(g[f"s{s}_{c}_hash_cnt"]), f"{where}: hash count"
    np.testing.assert_array_equal(cloud.offsets.numpy().T, g[f"s{s}_{c}_lattice_offset"], err_msg=f"{where}: lattice_offset")
    np.testing.assert_array_equal(cloud.keys.numpy(), _vertex_keys(g, s, c), err_msg=f"{where}: vertex keys")
    np.testing.assert_array_equal(
        cloud.keys[cloud.offsets].permute(2, 0, 1).numpy(), g[f"s{s}_{c}_keys"], err_msg=f"{where}: simplex keys")
    np.testing.assert_allclose(cloud.barycentric.numpy().T, g[f"s{s}_{c}_barycentric"], rtol=0, atol=FLOAT_ATOL,
                               err_msg=f"{where}: barycentric")
    np.testing.assert_allclose(cloud.el_minus_gr.detach().numpy().T, g[f"s{s}_{c}_el_minus_gr"], rtol=0,
                               atol=FLOAT_ATOL, err_msg=f"{where}: el_minus_gr")
    np.testing.assert_array_equal(cloud.blur_neighbors.numpy().T, g[f"s{s}_{c}_blur_neighbors"],
                                  err_msg=f"{where}: blur_neighbors")


def test_lattice_constants(golden):
    np.testing.assert_array_equal(elevation_matrix().numpy(), golden["elevate_mat"])
    assert expected_std() == pytest.approx(float(golden["expected_std"]), rel=1e-15)
    np.testing.assert_array_equal(neighbor_offsets(1).numpy(), golden["filter_offsets_r1"])


@pytest.mark.parametrize("mode", ["exact", "reference"])
def test_lattice_scale0_exact(golden, pyramids, mode):
    for c in ("pc1", "pc2"):
        _check_cloud(golden, 0, c, getattr(pyramids[mode][0], c))


def test_lattice_reference_every_scale(golden, pyramids):
    pyramid = pyramids["reference"]
    assert len(pyramid) == _num_scales(golden)
    for s in range(_num_scales(golden)):
        for c in ("pc1", "pc2"):
            _check_cloud(golden, s, c, getattr(pyramid[s], c))


def test_lattice_reference_corr_indices(golden, pyramids):
    pyramid = pyramids["reference"]
    checked = 0
    for s in range(_num_scales(golden)):
        if f"s{s}_pc2_corr_indices" not in golden:
            assert pyramid[s].corr_pc2 is None, f"scale {s}: correlation tables where the reference has none"
            continue
        np.testing.assert_array_equal(pyramid[s].corr_pc1.numpy().T, golden[f"s{s}_pc1_corr_indices"],
                                      err_msg=f"scale {s}: pc1_corr_indices")
        np.testing.assert_array_equal(pyramid[s].corr_pc2.permute(1, 2, 0).numpy(), golden[f"s{s}_pc2_corr_indices"],
                                      err_msg=f"scale {s}: pc2_corr_indices")
        checked += 1
    if checked == 0:
        pytest.skip("this golden set has no correlation scale")


def test_lattice_reference_next_scale_points(golden):
    """Scale s+1's points from scale s's golden vertices, bit for bit (README step 10)."""
    factors = golden["scales_filter_map"][:, 0]
    for s in range(1, _num_scales(golden)):
        for c in ("pc1", "pc2"):
            keys = torch.from_numpy(_vertex_keys(golden, s - 1, c))
            points = reference_next_points(keys, float(factors[s - 1]), float(factors[s]))
            np.testing.assert_array_equal(points.numpy().T, golden[f"s{s}_{c}_points"], err_msg=f"scale {s} {c}")


def test_lattice_simplex_from_stored_points(golden):
    """Each scale on its own: elevation and simplex from the stored points reproduce that scale's arrays."""
    for s in range(_num_scales(golden)):
        for c in ("pc1", "pc2"):
            simplex = enclosing_simplex(elevate(torch.from_numpy(golden[f"s{s}_{c}_points"]).t()))
            np.testing.assert_array_equal(simplex.vertex_keys.permute(1, 2, 0).numpy(), golden[f"s{s}_{c}_keys"],
                                          err_msg=f"scale {s} {c}: keys")
            np.testing.assert_allclose(simplex.barycentric.numpy().T, golden[f"s{s}_{c}_barycentric"], rtol=0,
                                       atol=FLOAT_ATOL, err_msg=f"scale {s} {c}: barycentric")
            np.testing.assert_allclose(simplex.el_minus_gr.numpy().T, golden[f"s{s}_{c}_el_minus_gr"], rtol=0,
                                       atol=FLOAT_ATOL, err_msg=f"scale {s} {c}: el_minus_gr")

