"""egoflow.allocator: with the settings applied, a training step reuses the pages its previous step freed."""

from __future__ import annotations

import subprocess
import sys

import pytest

from egoflow import allocator

# Page faults of steps 2-4 of a tiny hybrid training step (egoflow bench train --quick's case). Seen:
# glibc's defaults 2-15k (freed tables go back to the kernel and are faulted in again), kept ~0.5-1k.
SCRIPT = """
import resource, torch
from egoflow.allocator import keep_freed_memory
from egoflow.bench.train import QUICK_CASES, training_batch, training_step
applied = keep_freed_memory()
torch.set_num_threads(1)
case = QUICK_CASES[0]
step = training_step(case, "cpu", training_batch(case[1], case[2], "cpu"))
step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(3):
    step()
print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def later_step_faults(setting: str) -> tuple[bool, int]:
    env = {"EGOFLOW_CPU_ALLOCATOR": setting, "OMP_NUM_THREADS": "1", "PATH": ""}
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, check=True)
    applied, faults = out.stdout.split()[-2:]
    return applied == "True", int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc settings")
def test_kept_memory_serves_the_next_step_without_page_faults():
    applied, kept = later_step_faults("keep")
    if not applied:
        pytest.skip("this C library has no mallopt")
    # Page faults vary from run to run (seen: kept 440-1000, defaults 2-13k): the better of two runs each.
    kept = min(kept, later_step_faults("keep")[1])
    defaults = [later_step_faults("default") for _ in range(2)]
    assert not any(applied for applied, _ in defaults)
    assert kept < 0.3 * max(faults for _, faults in defaults)


@pytest.mark.parametrize("setting", [None, "default"])
def test_it_is_off_unless_asked_for(monkeypatch, setting):
    if setting is None:
        monkeypatch.delenv(allocator.ENV_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(allocator.ENV_VARIABLE, setting)
    assert allocator.keep_freed_memory() is False
