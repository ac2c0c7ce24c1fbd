"""`egoflow bench lattice`: the 7-scale lattice build of two street-like clouds, per pair.

Published reference, printed beside ours (it cannot run here: it is the published HPLFlowNet's
data-side generator, numba + C hash): 826 ms per pair with 1 thread, 830 ms with 2, measured on
the same kind of scene and machine kind on another day (docs/LATTICE_NOTES.md, 2-core CPU), batch 1 (it
has no batching). The machine marker of this run says how fast the machine ran today. On the CPU the
same build with sorted tables (``build_lattice(tables="sorted")``, the path of other devices) is the
same-run baseline of the default compiled hash tables.
"""

from __future__ import annotations

import numpy as np
import torch

from egoflow.bench.peak_memory import peak_in_fresh_process
from egoflow.bench.rows import BenchRow
from egoflow.bench.timing import median_time
from egoflow.lattice.build import build_lattice
from egoflow.lattice.scales import PAPER_SCALES

REFERENCE_MS = {1: 826.0, 2: 830.0}
REFERENCE_NAME = "reference generator, docs/LATTICE_NOTES.md, 2-core CPU"


def _sample_rect(rng, n, lo, hi):
    return rng.uniform(lo, hi, size=(n, 3))


def street_scene(num_points: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Two (N, 3) float32 clouds: ground, facades, back wall and boxes; pc2 = 2° yaw + (0.3, 0.02, -0.8) + 1 cm noise.

    Camera-like frame as in the reference's measurements: x ∈ [-15, 15], y ∈ [-5, 1.6]
    (ground at y = 1.6), z ∈ [0.5, 35]. pc2 is shuffled (no correspondence).
    """
    rng = np.random.default_rng(seed)
    n_ground, n_facade, n_wall = int(0.4 * num_points), int(0.3 * num_points), int(0.1 * num_points)
    n_boxes = num_points - n_ground - n_facade - n_wall
    ground = _sample_rect(rng, n_ground, (-15, 1.6, 0.5), (15, 1.6, 35))
    facade = _sample_rect(rng, n_facade, (-15, -5, 0.5), (-15, 1.6, 35))
    facade[rng.random(n_facade) < 0.5, 0] = 15
    wall = _sample_rect(rng, n_wall, (-15, -5, 35), (15, 1.6, 35))
    # 6 boxes standing on the ground; each point lies on one face of its box.
    centres = np.stack([rng.uniform(-12, 12, 6), np.zeros(6), rng.uniform(4, 30, 6)], 1)
    half = rng.uniform((0.8, 0.6, 0.8), (2.0, 1.5, 2.5), size=(6, 3))
    centres[:, 1] = 1.6 - half[:, 1]
    box = rng.integers(0, 6, n_boxes)
    local = rng.uniform(-1, 1, size=(n_boxes, 3))
    face_axis = rng.integers(0, 3, n_boxes)
    local[np.arange(n_boxes), face_axis] = np.sign(rng.uniform(-1, 1, n_boxes))
    boxes = centres[box] + local * half[box]
    pc1 = np.concatenate([ground, facade, wall, boxes]).astype(np.float32)
    yaw = np.deg2rad(2.0)
    rot = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    pc2 = pc1 @ rot.T + np.array([0.3, 0.02, -0.8]) + rng.normal(0, 0.01, size=pc1.shape)
    return pc1, rng.permutation(pc2).astype(np.float32)


def lattice_step(num_points: int, batch: int, mode: str, device: str):
    """One batch of street-scene pairs, and the build to measure (for :func:`peak_in_fresh_process`)."""
    pairs = [street_scene(num_points, seed) for seed in range(batch)]
    pc1 = torch.from_numpy(np.stack([p[0] for p in pairs])).to(device)
    pc2 = torch.from_numpy(np.stack([p[1] for p in pairs])).to(device)
    return lambda: build_lattice(pc1, pc2, PAPER_SCALES, mode=mode)


def run(device: str = "cpu", repeats: int = 10, quick: bool = False) -> list[BenchRow]:
    num_points = 1024 if quick else 8192
    batches = (1, 2) if quick else (1, 8)
    repeats = min(repeats, 3) if quick else max(repeats, 10)
    threads = (1, 2) if device == "cpu" and not quick else (torch.get_num_threads(),)
    pairs = [street_scene(num_points, seed) for seed in range(max(batches))]
    pc1 = torch.from_numpy(np.stack([p[0] for p in pairs])).to(device)
    pc2 = torch.from_numpy(np.stack([p[1] for p in pairs])).to(device)

    rows, peaks = [], {}
    saved_threads = torch.get_num_threads()
    try:
        for n_threads in threads:
            torch.set_num_threads(n_threads)
            for mode, batch_sizes in (("exact", batches), ("reference", batches[:1])):
                for b in batch_sizes:
                    ms = median_time(lambda: build_lattice(pc1[:b], pc2[:b], PAPER_SCALES, mode=mode),
                                     repeats, device).wall_ms
                    # On the CPU the default tables are the compiled hash tables; the sorted ones (every other
                    # device's path) are the same-run baseline.
                    sorted_ms = None if device != "cpu" else median_time(
                        lambda: build_lattice(pc1[:b], pc2[:b], PAPER_SCALES, mode=mode, tables="sorted"),
                        repeats, device).wall_ms
                    if (mode, b) not in peaks:  # memory does not depend on the thread count
                        peaks[mode, b] = peak_in_fresh_process(lattice_step, num_points, b, mode, device, device=device)
                    sizes = build_lattice(pc1[:1], pc2[:1], PAPER_SCALES, mode=mode)
                    rows.append(BenchRow(
                        what=f"lattice build, 7 scales, {mode}, batch {b}, {n_threads} thread(s), per pair",
                        ours=ms / b,
                        baseline=None if sorted_ms is None else sorted_ms / b,
                        baseline_name="sorted tables (other devices' path), same run",
                        reference=None if quick else REFERENCE_MS.get(n_threads, REFERENCE_MS[2]),
                        reference_name=REFERENCE_NAME,
                        notes=f"{num_points} pts/cloud, median of {repeats}; s0 H = "
                              f"{sizes[0].pc1.num_vertices}/{sizes[0].pc2.num_vertices}; "
                              f"peak +{peaks[mode, b]:.0f} MiB for the batch"
                              + ("; quick: the reference's figure is for 8192 pts, not shown" if quick else ""),
                        extra={"batch": b, "threads": n_threads, "mode": mode, "device": device,
                               "points": num_points, "total_ms": ms,
                               "peak_mib": peaks[mode, b]},
                    ))
    finally:
        torch.set_num_threads(saved_threads)
    return rows
