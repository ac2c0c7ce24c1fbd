"""egoflow.allocator: with the settings applied, freed blocks are served again without page faults."""

from __future__ import annotations

import subprocess
import sys

import pytest

from egoflow import allocator

# Blocks of 1, 2, ..., 30 MiB, each freed before the next, as a lattice step's tables of growing lattices.
# With glibc's defaults each block is larger than the dynamic mmap threshold (the largest block freed so
# far), so each is a fresh mmap faulted in page by page: 1 + 2 + ... + 30 MiB, ~119 thousand pages. With
# the settings they come from the heap, which keeps what was freed: only its growth faults (seen 13-21k).
# A training step is noisier (defaults 1-30 thousand per tiny step, kept mostly < 10, docs/performance.md),
# so the test asserts on this sequence.
SCRIPT = """
import resource, torch
from egoflow.allocator import keep_freed_memory
applied = keep_freed_memory()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for mib in range(1, 31):
    block = torch.ones(mib << 18)
    del block
print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def growing_block_faults(setting: str) -> tuple[bool, int]:
    env = {"EGOFLOW_CPU_ALLOCATOR": setting, "OMP_NUM_THREADS": "1", "PATH": ""}
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, check=True)
    applied, faults = out.stdout.split()[-2:]
    return applied == "True", int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc settings")
def test_kept_memory_serves_freed_blocks_without_page_faults():
    applied, kept = growing_block_faults("keep")
    if not applied:
        pytest.skip("this C library has no mallopt")
    default_applied, defaults = growing_block_faults("default")
    assert not default_applied
    assert kept < 0.3 * defaults


@pytest.mark.parametrize("setting", [None, "default"])
def test_it_is_off_unless_asked_for(monkeypatch, setting):
    if setting is None:
        monkeypatch.delenv(allocator.ENV_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(allocator.ENV_VARIABLE, setting)
    assert allocator.keep_freed_memory() is False
