"""Shared fixtures: the golden directory (EGOFLOW_GOLDEN_DIR, default ../shared/golden)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def golden_dir() -> Path:
    return Path(os.environ.get("EGOFLOW_GOLDEN_DIR", REPO.parent / "shared" / "golden"))


def load_golden(name: str) -> dict:
    """Arrays of one golden .npz as a dict; skips the calling test (with the reason) when it is absent."""
    path = golden_dir() / name
    if not path.is_file():
        pytest.skip(f"golden file {path} not present")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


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
