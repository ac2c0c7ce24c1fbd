"""egoflow.base.allocator and its callers (the CLI's option, the converter workers): with the settings applied,
freed blocks are served again without page faults."""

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
import resource
{imports}
applied = {apply}
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for mib in range(1, 31):
    block = {block}
    del block
print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""
# The CLI's option around torch tensors, and the converter workers' setting around numpy arrays.
TRAINING = dict(imports="import torch\nfrom egoflow.allocator import keep_freed_memory_if_asked",
                apply="keep_freed_memory_if_asked()", block="torch.ones(mib << 18)")
CONVERTER = dict(imports="import numpy as np\nfrom egoflow.data_prep.flyingthings.pool import WORKER_TRIM_THRESHOLD\n"
                         "from egoflow.base.allocator import keep_freed_memory",
                 apply="keep_freed_memory(WORKER_TRIM_THRESHOLD)", block="np.ones(mib << 17)")


def growing_block_faults(user: dict, setting: str, apply: bool = True) -> tuple[bool, int]:
    # numpy asks for transparent huge pages for large arrays, which would count 2 MiB pages, not pages.
    env = {"EGOFLOW_CPU_ALLOCATOR": setting, "OMP_NUM_THREADS": "1", "PATH": "", "NUMPY_MADVISE_HUGEPAGE": "0"}
    script = SCRIPT.format(**{**user, "apply": user["apply"] if apply else "False"})
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, check=True)
    applied, faults = out.stdout.split()[-2:]
    return applied == "True", int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc settings")
def test_kept_memory_serves_freed_blocks_without_page_faults():
    applied, kept = growing_block_faults(TRAINING, "keep")
    if not applied:
        pytest.skip("this C library has no mallopt")
    default_applied, defaults = growing_block_faults(TRAINING, "default")
    assert not default_applied
    assert kept < 0.3 * defaults


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc settings")
def test_the_converter_workers_setting_serves_freed_arrays_without_page_faults():
    applied, kept = growing_block_faults(CONVERTER, "default")
    if not applied:
        pytest.skip("this C library has no mallopt")
    _, defaults = growing_block_faults(CONVERTER, "default", apply=False)
    assert kept < 0.3 * defaults


@pytest.mark.parametrize("setting", [None, "default"])
def test_it_is_off_unless_asked_for(monkeypatch, setting):
    if setting is None:
        monkeypatch.delenv(allocator.ENV_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(allocator.ENV_VARIABLE, setting)
    assert allocator.keep_freed_memory_if_asked() is False
