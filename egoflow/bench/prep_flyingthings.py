"""`egoflow bench prep_flyingthings`: FlyingThings3D conversion speed and size at the real 960x540.

Raw pairs in the subset's formats (negative-disparity PFM, .flo, occlusion PNGs) are made from an
analytic depth map and a rigid camera motion, so no dataset is needed. The reference converter's
figure, measured on this machine kind on another day (docs/performance.md), is printed beside ours:
75.6 ms per pair in one process. For bytes its format (two float32 .npy clouds, 7.5 MB per pair on the real
data) is sized in the same run for the bench's own points, which outnumber the real data's. The
conversion is CPU work: ``device`` is ignored.
"""

from __future__ import annotations

import resource
import shutil
import statistics
import tempfile
from pathlib import Path

import numpy as np

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.data_prep.camera import CV_TO_HPL, Intrinsics, backproject_hpl
from egoflow.data_prep.flyingthings.backproject import backproject, read_raw_pair
from egoflow.data_prep.flyingthings.convert import ConvertSettings, convert_split
from egoflow.data_prep.flyingthings.index import FRAME_FILES, FUTURE_FILES, subset_file
from egoflow.data_prep.flyingthings.pool import WORKER_TRIM_THRESHOLD
from egoflow.base.allocator import keep_freed_memory
from egoflow.data_prep.flyingthings.plan import PairTask, SplitPlan
from egoflow.data_prep.io.flo import write_flo
from egoflow.data_prep.io.label_png import write_occlusion
from egoflow.data_prep.io.pfm import write_pfm
from egoflow.bench.peak_memory import peak_in_fresh_process
from egoflow.bench.rows import BenchRow
from egoflow.bench.timing import median_time

REFERENCE_MS_PER_PAIR = 75.6
REFERENCE_MB_PER_PAIR = 7.5
REFERENCE_NAME = "reference converter, one process, this machine kind, another day"
HEIGHT, WIDTH = 540, 960


def write_raw_pair(split_dir: Path, index: int, camera: Intrinsics) -> None:
    """One full-size pair of a static scene seen by a moving camera: a receding floor (part of it
    beyond 35), a few nearer blocks, ~20 % occluded pixels."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    depth = 8.0 + 32.0 * (1.0 - v / HEIGHT) + 2.0 * np.sin(u / 47.0)
    for left, top, size, z in ((100, 150, 120, 6.0), (400, 80, 200, 11.0), (700, 250, 160, 4.0)):
        block = (u >= left) & (u < left + size) & (v >= top) & (v < top + size)
        depth[block] = z
    cv1 = backproject_hpl(u, v, depth, camera.focal, camera.cx, camera.cy) * CV_TO_HPL
    yaw = np.deg2rad(1.0)
    rotation = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    cv2 = cv1 @ rotation.T + np.array([0.05, 0.0, -0.5])
    u2 = camera.focal * cv2[..., 0] / cv2[..., 2] + camera.cx
    v2 = camera.focal * cv2[..., 1] / cv2[..., 2] + camera.cy
    disparity = -camera.focal * camera.baseline / depth
    change = -camera.focal * camera.baseline / cv2[..., 2] - disparity
    pattern = np.sin(u / 13.0) * np.sin(v / 17.0)
    name = f"{index:07d}"
    write_pfm(split_dir / f"disparity/left/{name}.pfm", disparity.astype(np.float32))
    write_pfm(split_dir / f"disparity_change/left/into_future/{name}.pfm", change.astype(np.float32))
    write_flo(split_dir / f"flow/left/into_future/{name}.flo", np.stack([u2 - u, v2 - v], -1).astype(np.float32))
    write_occlusion(split_dir / f"disparity_occlusions/left/{name}.png", pattern > 0.8)
    write_occlusion(split_dir / f"flow_occlusions/left/into_future/{name}.png",
                    (pattern < -0.85) | (u2 < 0) | (u2 > WIDTH - 1) | (v2 < 0) | (v2 > HEIGHT - 1))


def make_split(split_dir: Path, pairs: int, camera: Intrinsics) -> SplitPlan:
    """`pairs` copies of one raw pair (index 0000000, 0000001, …) and a plan converting them."""
    write_raw_pair(split_dir, 0, camera)
    for i in range(1, pairs):
        for pattern in (FRAME_FILES | FUTURE_FILES).values():
            shutil.copyfile(subset_file(split_dir, pattern, 0), subset_file(split_dir, pattern, i))
    tasks = [PairTask(i, f"bench frame {i}->{i + 1}", np.eye(4), "bench") for i in range(pairs)]
    return SplitPlan("train", split_dir, index=None, candidates=pairs, tasks=tasks)


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the converter's pool workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _convert(plan: SplitPlan, out: Path, settings: ConvertSettings, repeats: int) -> tuple[float, float, int]:
    """(median wall seconds per pair, CPU seconds per pair of all processes, bytes per pair) of whole
    conversions, writing included."""
    times, cpu, size = [], [], 0
    for _ in range(repeats):
        start = _cpu_seconds()
        report = convert_split(plan, out, settings, created_by="egoflow bench prep_flyingthings")
        cpu.append((_cpu_seconds() - start) / report.written)
        times.append(report.seconds / report.written)
        size = report.bytes_written // report.written
    return statistics.median(times), statistics.median(cpu), size


def pair_step(split_dir: Path, camera: Intrinsics):
    keep_freed_memory(WORKER_TRIM_THRESHOLD)  # as in the converter's workers
    return lambda: backproject(read_raw_pair(split_dir, 0), camera, MAX_DEPTH_M)


def run(device: str = "cpu", repeats: int = 10, quick: bool = False) -> list[BenchRow]:
    camera = Intrinsics()
    pairs = 4 if quick else 16
    conversions = 1 if quick else max(1, min(repeats, 3))
    rows = []
    with tempfile.TemporaryDirectory(prefix="egoflow-bench-ft3d-") as tmp:
        plan = make_split(Path(tmp) / "subset" / "train", pairs, camera)
        out = Path(tmp) / "out"
        keep_freed_memory(WORKER_TRIM_THRESHOLD)  # as in the converter's workers
        memory = peak_in_fresh_process(pair_step, plan.split_dir, camera)
        cloud = backproject(read_raw_pair(plan.split_dir, 0), camera, MAX_DEPTH_M)
        timing = median_time(lambda: backproject(read_raw_pair(plan.split_dir, 0), camera, MAX_DEPTH_M), max(repeats, 3))
        # CPU time is less disturbed than wall time when other work shares the cores.
        rows.append(BenchRow("read + back-project one 960x540 pair, one process", timing.wall_ms, "ms",
                             reference=REFERENCE_MS_PER_PAIR, reference_name=REFERENCE_NAME,
                             notes=f"{len(cloud.pc1)} points; CPU {timing.cpu_ms:.1f} ms; goal <= 25 ms"))
        rows.append(BenchRow("  peak memory per pair", memory, "MiB",
                             notes="above the process before the pair, first pair of a fresh process "
                                   "(a worker's working set)"))
        for workers in (0, 1, 2):
            settings = ConvertSettings(camera=camera, workers=workers, overwrite=True)
            seconds, cpu, size = _convert(plan, out, settings, conversions)
            what = "in the main process" if workers == 0 else f"{workers} worker process{'es' if workers > 1 else ''}"
            rows.append(BenchRow(f"convert {pairs} pairs incl. HDF5 write ({settings.compression}), {what}",
                                 1.0 / seconds, "pairs/s", higher_is_better=True,
                                 reference=1000.0 / REFERENCE_MS_PER_PAIR, reference_name=REFERENCE_NAME,
                                 notes=f"{seconds * 1e3:.1f} ms/pair; CPU {cpu * 1e3:.1f} ms/pair, all processes"))
        # np.save of pc1 and pc2, (N, 3) float32 each, with its 128-byte header.
        reference_bytes = 2 * (128 + len(cloud.pc1) * 3 * 4)
        for codec in ("none", "lzf+shuffle", "gzip4+shuffle"):
            settings = ConvertSettings(camera=camera, workers=0, overwrite=True, compression=codec)
            seconds, cpu, size = _convert(plan, out, settings, conversions)
            rows.append(BenchRow(f"bytes per pair, {codec}", size / 1e6, "MB", reference_bytes / 1e6,
                                 "the reference's format (two float32 .npy clouds) for the same points, same run",
                                 notes=f"one process: {seconds * 1e3:.1f} ms/pair, CPU {cpu * 1e3:.1f} ms/pair; "
                                       f"the reference's mean on the real data: {REFERENCE_MB_PER_PAIR} MB"))
    return rows
