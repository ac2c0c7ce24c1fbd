"""The machine-speed marker printed with every benchmark: float32 and bfloat16 matmul GFLOP/s and memory
copy GB/s, measured in the same run.

A published reference figure was measured on another day, and a shared machine's speed moves by up
to 3x with other load: a ratio against it says little about us. The marker says how fast this
machine ran today, so our absolute figures can be set beside the reference's (and beside the
reference's own marker, where that is known) without dividing by a constant.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch

from egoflow.bench.timing import median_time

MATMUL_SIZE = 2048
# bfloat16 on a smaller square: a CPU without bf16 instructions (AVX512-BF16, AMX) emulates it at well under
# 1 GFLOP/s, where the 2048² product would take minutes.
BF16_MATMUL_SIZE = 512
COPY_BYTES = 256 * 2**20
# The published reference figures (docs/LATTICE_NOTES.md, docs/performance.md) were measured on this
# project's 2-core machine kind without a speed marker: the marker of their day is unknown.
REFERENCE_MARKER = "unknown"


@dataclass(frozen=True)
class MachineSpeed:
    matmul_gflops: float  # float32 square matmul, current torch thread setting
    copy_gbs: float       # bytes read + written per second copying a large float32 buffer
    threads: int
    load: float           # 1-minute load average at the start (other jobs on the machine)
    device: str
    bf16_matmul_gflops: float = float("nan")  # a bfloat16 square matmul (bf16-mixed's products), BF16_MATMUL_SIZE

    def describe(self) -> str:
        where = f"{self.threads} thread{'s' if self.threads > 1 else ''}" if self.device == "cpu" else self.device
        return (f"machine marker, this run: float32 matmul {self.matmul_gflops:.0f} GFLOP/s, bf16 matmul "
                f"{self.bf16_matmul_gflops:.0f} GFLOP/s, memory copy {self.copy_gbs:.1f} GB/s ({where}, load "
                f"average {self.load:.1f} on {os.cpu_count()} cores)")


def matmul_gflops(device: str = "cpu", repeats: int = 5, size: int = MATMUL_SIZE,
                  dtype: torch.dtype = torch.float32) -> float:
    """Square matmul throughput (GFLOP/s) in ``dtype`` with the current thread setting."""
    a = torch.randn(size, size, device=device, dtype=dtype)
    b = torch.randn(size, size, device=device, dtype=dtype)
    return 2 * size**3 / median_time(lambda: a @ b, max(repeats, 3), device).wall_s / 1e9


def copy_gbs(device: str = "cpu", repeats: int = 5, nbytes: int = COPY_BYTES) -> float:
    """Memory copy bandwidth (GB/s, read + write) of a float32 buffer far larger than the caches."""
    source = torch.rand(nbytes // 4, device=device)
    target = torch.empty_like(source)
    return 2 * nbytes / median_time(lambda: target.copy_(source), max(repeats, 3), device).wall_s / 1e9


def measure(device: str = "cpu", quick: bool = False) -> MachineSpeed:
    """The marker; ``quick`` uses smaller sizes (a smoke run: less stable figures)."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    size, bf16_size, nbytes = (1024, 256, 32 * 2**20) if quick else (MATMUL_SIZE, BF16_MATMUL_SIZE, COPY_BYTES)
    return MachineSpeed(matmul_gflops(device, size=size), copy_gbs(device, nbytes=nbytes),
                        torch.get_num_threads(), load, device,
                        bf16_matmul_gflops=matmul_gflops(device, size=bf16_size, dtype=torch.bfloat16))
