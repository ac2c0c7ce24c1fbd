"""`egoflow bench store`: bytes and read time per pair for HDF5 compression and chunking choices.

Clouds are back-projected from analytic depth maps with sharp object edges, stored in
image row order as the converters do: a FlyingThings3D-like frame (960x540, f = 1050,
float disparities, ~300k points after masks) and a KITTI-like frame (1242x375, f = 721,
disparities quantised to 1/256 px, ground and far points removed, ~8k-40k points, with
a "static" mask). Baseline: the same pairs stored uncompressed, in the same run.
Read times are warm-cache (the file was just written): they measure HDF5 and the codec,
not the disk, which is what a DataLoader sees once the OS has cached the file.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.data_prep.camera import backproject_hpl
from egoflow.data_prep.store.compression import DEFAULT_COMPRESSION, NO_COMPRESSION, Compression
from egoflow.data_prep.store.reader import PairStore
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter
from egoflow.bench.rows import BenchRow
from egoflow.bench.timing import median_time

CANDIDATES = [
    Compression("lzf"),
    Compression("lzf", shuffle=True),
    Compression("gzip", 1),
    Compression("gzip", 4),
    Compression("gzip", 1, shuffle=True),
    Compression("gzip", 4, shuffle=True),
    Compression("gzip", 9, shuffle=True),
    Compression("gzip", 1, shuffle=True, chunk_rows=4096),
    Compression("gzip", 1, shuffle=True, chunk_rows=65536),
    Compression("lzf", shuffle=True, chunk_rows=65536),
]


def _depth_scene(rng: np.random.Generator, height: int, width: int, f: float, cy: float, *, road: bool):
    """Depth (H, W) of a smooth backdrop plus boxes at varied depths, and each pixel's object id."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    far = 55.0 if road else 36.0  # KITTI: most of the backdrop lies beyond the 35 m cut
    depth = far + 8.0 * np.sin(u / width * 3.0 + rng.uniform(0, 6)) + 6.0 * np.cos(v / height * 2.0)
    if road:  # a ground plane 1.65 m below the camera where its rays meet it
        below = v > cy + 1
        depth = np.where(below, np.minimum(depth, 1.65 * f / np.maximum(v - cy, 1e-6)), depth)
    objects = np.zeros((height, width), np.int32)
    for k in range(1, 9):
        u0, v0 = rng.uniform(0, width), rng.uniform(0, height)
        du, dv = rng.uniform(0.03, 0.12 if road else 0.25) * width, rng.uniform(0.05, 0.3) * height
        z = rng.uniform(4.0, 25.0) + 0.3 * (u - u0) / du  # slanted faces
        inside = (np.abs(u - u0) < du) & (np.abs(v - v0) < dv) & (z < depth)
        depth, objects = np.where(inside, z, depth), np.where(inside, k, objects)
    return depth, objects


def synthetic_record(rng, pair_id: str, *, kitti: bool) -> PairRecord:
    """A KITTI-like (1242x375, with a road and 16-bit disparity steps) or FlyingThings3D-like (960x540) pair:
    a backdrop and eight boxes, each moving on its own, as the store and data benchmarks write them."""
    height, width, f = (375, 1242, 721.5) if kitti else (540, 960, 1050.0)
    cx, cy, baseline = (width - 1) / 2, (height - 1) / 2, (0.54 if kitti else 1.0)
    depth, objects = _depth_scene(rng, height, width, f, cy, road=kitti)
    disparity = (f * baseline / depth).astype(np.float32)
    if kitti:
        disparity = np.round(disparity * 256) / 256  # 16-bit PNG quantisation
    z = f * baseline / disparity.astype(np.float64)
    v, u = np.mgrid[0:height, 0:width]
    pc1 = backproject_hpl(u, v, z, f, cx, cy)
    angle = rng.normal(0, 0.02, 3)
    rotation = _rotation(angle)
    motion = pc1 @ rotation.T + rng.normal(0, 0.3, 3) - pc1
    moving = rng.normal(0, 0.5, (9, 3))
    moving[0] = 0
    flow = motion + moving[objects]
    keep = z < MAX_DEPTH_M
    keep &= (pc1[..., 1] >= -1.4) if kitti else (np.hypot(np.sin(u / 37.0), np.cos(v / 23.0)) > 0.75)
    if kitti:  # semi-dense LiDAR-based disparity: lower image part only, with gaps
        keep &= (v > 0.4 * height) & (np.sin(u / 5.0 + v / 3.0) > -0.2)
    masks = {"static": (objects[keep] == 0)} if kitti else {}
    proj = np.array([[f, 0, cx, 0], [0, f, cy, 0], [0, 0, 1, 0]], dtype=np.float64)
    return PairRecord(pair_id, pc1[keep].astype(np.float32), flow[keep].astype(np.float32), pair_id, proj,
                      (height, width), masks=masks)


def _rotation(angle: np.ndarray) -> np.ndarray:
    a, b, c = angle
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _measure(records: list[PairRecord], compression: Compression, folder: Path, repeats: int):
    """(bytes per pair on disk, read ms per pair (median pass over the file), write ms per pair)."""
    path = folder / (compression.name.replace(" ", "_").replace(",", "") + ".h5")
    start = time.perf_counter()
    with PairWriter(path, dataset="synthetic", split="bench", created_by="egoflow bench store",
                    overwrite=True, compression=compression) as writer:
        for record in records:
            writer.write(record)
    write_ms = (time.perf_counter() - start) * 1e3 / len(records)
    with PairStore(path) as store:  # the warm-up pass opens the file outside the timing
        read_ms = median_time(lambda: [store[pair_id] for pair_id in store.ids], repeats).wall_ms / len(records)
    size = path.stat().st_size / len(records)
    path.unlink()
    return size, read_ms, write_ms


def run(device: str = "cpu", repeats: int = 10, quick: bool = False) -> list[BenchRow]:
    """Rows per cloud kind and candidate: MB per pair and read ms per pair, each against uncompressed."""
    rng = np.random.default_rng(0)
    kinds = {"FlyingThings3D-like": [synthetic_record(rng, f"{i:07d}", kitti=False) for i in range(1 if quick else 3)],
             "KITTI-like": [synthetic_record(rng, f"{i:06d}", kitti=True) for i in range(2 if quick else 8)]}
    candidates = CANDIDATES[:3] if quick else CANDIDATES
    rows: list[BenchRow] = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind, records in kinds.items():
            points = [len(r.pc1) for r in records]
            label = f"{kind} ({min(points) // 1000}k-{max(points) // 1000}k pts)"
            base_size, base_read, base_write = _measure(records, NO_COMPRESSION, Path(tmp), repeats)
            for compression in candidates:
                size, read, write = _measure(records, compression, Path(tmp), repeats)
                tag = " (default)" if compression == DEFAULT_COMPRESSION else ""
                rows.append(BenchRow(f"{label} {compression.name}{tag}: size", size / 1e6, "MB/pair",
                                     base_size / 1e6, "uncompressed, same run",
                                     notes=f"write {write:.0f} ms/pair (uncompressed {base_write:.0f})"))
                rows.append(BenchRow(f"{label} {compression.name}{tag}: read", read, "ms/pair", base_read,
                                     "uncompressed, same run", notes="full pair, warm cache"))
    return rows
