"""`egoflow bench prep_kitti`: KITTI conversion speed on full-size (1242×375) synthetic scenes.

Published reference, printed beside ours: the reference preprocessing (HPLFlowNet's
process_kitti.py, a Python loop over the pixels) took 720 ms per dense 1242×375 scene in one
process on this project's 2-core machine kind, another day (docs/performance.md). Rows: the
per-scene work without the HDF5 write (read 4 PNGs + the calibration, back-project, fit the pose,
ground rule) as wall and as CPU time (the latter is what to compare when other jobs share the
cores), then whole runs of the command's converter (all of that plus writing OUT/training.h5 with
the command's default compression), with 1 and 2 worker processes (the main process writes while
the workers compute).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from egoflow.data_prep.kitti.convert import KittiOptions, convert_kitti, convert_scene, plan_scenes
from egoflow.data_prep.synthetic.kitti_tree import render_kitti_tree
from egoflow.bench.peak_memory import peak_in_fresh_process
from egoflow.bench.rows import BenchRow
from egoflow.bench.timing import median_time

REFERENCE_MS_PER_SCENE = 720.0
REFERENCE = "reference process_kitti.py, 1 process, this machine kind, another day"


def scene_step(paths, options: KittiOptions):
    return lambda: convert_scene(paths, options)


def run(device: str = "cpu", repeats: int = 3, quick: bool = False) -> list[BenchRow]:
    """Timings are medians over `repeats` passes over the scenes (after one warm-up pass)."""
    num_scenes = 2 if quick else 4
    with tempfile.TemporaryDirectory(prefix="egoflow-bench-kitti-") as tmp:
        tmp = Path(tmp)
        render_kitti_tree(tmp / "tree", seed=0, num_scenes=num_scenes, size="full")
        options = KittiOptions(root=tmp / "tree" / "data_scene_flow", out=tmp / "out", all_scenes=True,
                               overwrite=True)
        _, tasks = plan_scenes(options)
        results = [convert_scene(paths, options) for paths in tasks]  # warm-up
        points = int(np.median([r.summary.points_before_ground for r in results]))

        # One pass over the scenes a step: per scene, the median pass over the number of scenes.
        timing = median_time(lambda: [convert_scene(paths, options) for paths in tasks], repeats, warmup=False)
        memory = peak_in_fresh_process(scene_step, tasks[0], options)
        what = f"read + back-project + pose + ground, per scene ({points} points)"
        rows = [BenchRow(what + ", wall", timing.wall_ms / num_scenes, "ms", reference=REFERENCE_MS_PER_SCENE,
                         reference_name=REFERENCE, notes="no HDF5 write"),
                BenchRow(what + ", CPU", timing.cpu_ms / num_scenes, "ms", reference=REFERENCE_MS_PER_SCENE,
                         reference_name=REFERENCE,
                         notes="process CPU time: what a busy shared machine does not inflate"),
                BenchRow("  peak memory per scene", memory, "MiB",
                         notes="above the process before the scene, first scene of a fresh process "
                               "(a worker's working set)")]

        for workers in (1, 2):
            run_options = KittiOptions(**{**options.__dict__, "workers": workers})
            whole = median_time(lambda: convert_kitti(run_options, created_by="bench"), repeats, warmup=False)
            rate = num_scenes / whole.wall_s
            rows.append(BenchRow(f"whole run incl. HDF5 write, {num_scenes} scenes, {workers} worker(s)", rate,
                                 "scenes/s", higher_is_better=True, reference=1e3 / REFERENCE_MS_PER_SCENE,
                                 reference_name=REFERENCE,
                                 notes=f"compression {options.compression}"))
    return rows
