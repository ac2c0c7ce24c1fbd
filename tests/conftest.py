"""Shared fixtures: golden test vectors, pair files for the data and training tests, devices, threads.

The golden vectors live in tests/golden/ (EGOFLOW_GOLDEN_DIR overrides; tests/golden/README.md describes every
array). A golden file that is missing fails its tests: the golden comparisons are the proof that egoflow
computes what the published code computes, so a clone without them must not pass green. Only with
EGOFLOW_ALLOW_MISSING_GOLDEN=1 (e.g. a held-out set that covers some files) do such tests skip, with the reason.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from poses import yaw_pose

REPO = Path(__file__).resolve().parents[1]


def _golden_dir() -> Path:
    return Path(os.environ.get("EGOFLOW_GOLDEN_DIR", REPO / "tests" / "golden"))


def _golden_path(name: str) -> Path:
    path = _golden_dir() / name
    if not path.is_file():
        reason = f"golden file {path} not present"
        if os.environ.get("EGOFLOW_ALLOW_MISSING_GOLDEN") == "1":
            pytest.skip(reason)
        pytest.fail(f"{reason} (set EGOFLOW_ALLOW_MISSING_GOLDEN=1 to skip instead)", pytrace=False)
    return path


def _load_golden(name: str) -> dict:
    with np.load(_golden_path(name)) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="session")
def golden_file():
    """``golden_file(name)``: the path of one golden file; fails (or skips, see above) when it is absent."""
    return _golden_path


@pytest.fixture(scope="session")
def load_golden():
    """``load_golden(name)``: the arrays of one golden .npz as a fresh dict; fails (or skips) when it is absent."""
    return _load_golden


PROJ = np.array([[100.0, 0, 50, 0], [0, 100.0, 30, 0], [0, 0, 1, 0]])


def _write_pairs(path, pairs=3, points=500, seed=0, with_pose=True):
    from egoflow.data_prep.store.schema import PairRecord
    from egoflow.data_prep.store.writer import PairWriter

    rng = np.random.default_rng(seed)
    with PairWriter(path, dataset="synthetic", split="train", created_by="test") as writer:
        for i in range(pairs):
            pc1 = rng.uniform([-5, -2, 1], [5, 2, 40], size=(points, 3)).astype(np.float32)
            pose = yaw_pose(2.0 + i, [0.1, 0.0, -0.5])
            flow = (pc1 @ pose[:3, :3].T + pose[:3, 3] - pc1).astype(np.float32)
            flow[:10] += 0.5  # a few non-rigid points
            writer.write(PairRecord(pair_id=f"{i:07d}", pc1=pc1, flow=flow, source=f"pair {i}", proj=PROJ,
                                    image_size=(60, 100), pose=pose if with_pose else None))
    return path


@pytest.fixture(scope="session")
def write_pairs():
    """``write_pairs(path, pairs=3, points=500, seed=0, with_pose=True)``: a schema-v1 file of random labelled
    pairs (a yaw-and-translate pose per pair, the first 10 points moving non-rigidly); returns the path."""
    return _write_pairs


def _tiny_checkpoint(path, variant: str = "decomposed", iters: int = 2):
    import torch

    from egoflow.training.config import resolve_run_config
    from egoflow.training.module import EgoFlowModule

    config = resolve_run_config(model="tiny", train={"mode": "hybrid", "batch_size": 1, "seed": 0,
                                                     "pose_init": "xavier"},
                                model_overrides={"variant": variant, "iters_train": iters, "iters_eval": iters})
    torch.manual_seed(0)
    module = EgoFlowModule(config)
    torch.save({"hyper_parameters": {"config": config}, "state_dict": module.state_dict()}, path)
    return path


@pytest.fixture(scope="session")
def tiny_checkpoint():
    """``tiny_checkpoint(path, variant="decomposed", iters=2)``: an untrained tiny model saved as `egoflow fit`
    saves it (weights and config), its pose regressor Xavier-initialised so that its pose, and so the
    ego-motion flow, is not the identity; returns the path."""
    return _tiny_checkpoint


@pytest.fixture(params=["cpu"] + (["cuda"] if __import__("torch").cuda.is_available() else []))
def device(request):
    """Every device test runs on the CPU, and on CUDA too where one is present."""
    return request.param


@pytest.fixture(scope="module")
def one_thread():
    """Results do not depend on the thread count; on a shared 2-core machine one thread avoids waiting for
    a busy second core at every small op. Modules opt in with ``pytestmark = pytest.mark.usefixtures(...)``."""
    torch = __import__("torch")
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)
