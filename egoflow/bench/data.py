"""`egoflow bench data`: data loading per training sample (read a pair, depth filter, draw 8192 + 8192
points, augment) against the bare HDF5 read of the same pair in the same run.

Pairs are the store benchmark's FlyingThings3D-like (960x540, ~300k points) and KITTI-like frames,
written with the store's default compression into a temporary file.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch

from egoflow.data_prep.store.reader import PairStore
from egoflow.data_prep.store.writer import PairWriter
from egoflow.bench.peak_memory import peak_in_fresh_process
from egoflow.bench.rows import BenchRow
from egoflow.bench.store import synthetic_record
from egoflow.bench.timing import median_time
from egoflow.data.dataset import PairDataset, SamplingConfig
from egoflow.data.config import DataConfig


def read_step(path: Path):
    torch.set_num_threads(1)
    store = PairStore(path)
    return lambda: store["0000000"]


def sample_step(path: Path, points: int, augment: bool):
    torch.set_num_threads(1)
    data = DataConfig(num_points=points) if augment else DataConfig(num_points=points, augment=None)
    # one pair read again and again: every pair (stride 1), the decomposed model's rigid augmentation
    cfg = SamplingConfig(num_points=data.num_points, max_depth=data.max_depth, stride=1, augment=data.augment,
                         keep_rigid=True, seed=0)
    dataset = PairDataset([path], cfg, train=True)
    return lambda: dataset[0]


def run(device: str = "cpu", repeats: int = 10, quick: bool = False) -> list[BenchRow]:
    # One thread, as in a DataLoader worker (PyTorch gives each worker one).
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run(repeats, quick)
    finally:
        torch.set_num_threads(saved)


def _run(repeats: int, quick: bool) -> list[BenchRow]:
    rng = np.random.default_rng(0)
    rows = []
    points = 2048 if quick else 8192
    with tempfile.TemporaryDirectory() as tmp:
        for kind, kitti in (("FlyingThings3D-like", False), ("KITTI-like", True)):
            path = Path(tmp) / f"{kind}.h5"
            record = synthetic_record(rng, "0000000", kitti=kitti)
            with PairWriter(path, dataset="synthetic", split="bench", created_by="egoflow bench data") as writer:
                writer.write(record)
            store = PairStore(path)
            bare = median_time(lambda: store["0000000"], repeats).wall_ms
            bare_memory = peak_in_fresh_process(read_step, path)
            for augment in (False, True):
                torch.manual_seed(0)
                ours = median_time(sample_step(path, points, augment), repeats).wall_ms
                rows.append(BenchRow(
                    what=f"{kind} pair ({len(record.pc1)} points) -> sample of {points}+{points}"
                         + (", augmented" if augment else ""),
                    ours=ours, unit="ms", baseline=bare, baseline_name="bare PairStore read, same run",
                    notes=f"median of {repeats}, 1 thread; ratio < 1 = cost over the read"))
                memory = peak_in_fresh_process(sample_step, path, points, augment)
                rows.append(BenchRow(
                    what="  peak memory" + (", augmented" if augment else ""), ours=memory,
                    unit="MiB", baseline=bare_memory, baseline_name="bare PairStore read, same run",
                    notes="above the process before the sample, first sample of a fresh process"))
            store.close()
    return rows
