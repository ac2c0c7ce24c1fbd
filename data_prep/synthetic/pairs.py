"""Schema-v1 HDF5 pairs rendered straight from random FlyingThings3D-like scenes.

Every pair is its own scene (moving camera, 2-3 independently moving boxes), drawn from
``default_rng([seed, split, index])``: the same seed gives the same file, a rerun skips the
pairs already written, and train and val never share a scene. Points are kept as the
FlyingThings3D conversion keeps them (visible in both frames, depth < ``max_depth`` in both),
then ``points`` of them are sampled.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from data_prep.store import PairRecord, PairWriter
from data_prep.synthetic.camera import Intrinsics
from data_prep.synthetic.flyingthings_tree import resolve_intrinsics
from data_prep.synthetic.layouts import flyingthings_scene
from data_prep.synthetic.poses import CV_TO_HPL, relative_pose_hpl, rows_times
from data_prep.synthetic.render import scene_flow

# 160x90 keeps the FlyingThings3D field of view (f = 1050 at 960 px) with ~14k pixels per view.
PAIRS_SMALL = Intrinsics(160, 90, 175.0, 79.5, 44.5)
PAIRS_FULL = Intrinsics(960, 540, 1050.0, 479.5, 269.5)
SPLITS = ("train", "val")
GENERATOR = "egoflow.synthetic.pairs v1"


def projection(intr: Intrinsics) -> np.ndarray:
    """P with [u, v, 1]ᵀ ∝ P·[S·p; 1] (docs/DESIGN.md ``proj``)."""
    return np.hstack([intr.matrix, np.zeros((3, 1))])


def synthetic_pair(seed: int, split: str, index: int, *, intr: Intrinsics = PAIRS_SMALL, points: int = 4096,
                   max_depth: float = 35.0) -> PairRecord:
    """One pair: pc1, flow (HPL frame), exact pose, and ``static`` (True off the moving boxes).

    Fewer than ``points`` points are kept when fewer pass the masks."""
    rng = np.random.default_rng([seed, SPLITS.index(split), index])
    scene = flyingthings_scene(rng, duration=1.0)
    c2w_1, c2w_2 = scene.camera.c2w(0.0), scene.camera.c2w(1.0)
    truth = scene_flow(scene.world, intr, 0.0, c2w_1, c2w_2)
    cv1 = truth.cv1.reshape(-1, 3)
    cv2 = truth.cv2.reshape(-1, 3)
    keep = (truth.view.hit.ravel() & ~truth.occluded.ravel()
            & (cv1[:, 2] < max_depth) & (cv2[:, 2] < max_depth))
    chosen = np.flatnonzero(keep)
    if chosen.size > points:
        chosen = np.sort(rng.choice(chosen, points, replace=False))
    pc1 = rows_times(cv1[chosen], CV_TO_HPL.T)
    pc2 = rows_times(cv2[chosen], CV_TO_HPL.T)
    return PairRecord(
        pair_id=f"{index:07d}",
        pc1=pc1.astype(np.float32),
        flow=(pc2 - pc1).astype(np.float32),
        source=f"synthetic seed {seed} {split} scene {index} frame 0->1",
        proj=projection(intr),
        image_size=(intr.height, intr.width),
        pose=relative_pose_hpl(c2w_1, c2w_2),
        masks={"static": truth.view.object_id.ravel()[chosen] == 0},
    )


def split_sizes(pairs: int, val_fraction: float) -> dict[str, int]:
    """Pairs per split; val gets round(pairs·val_fraction) (at least 1 when pairs ≥ 2 and the fraction > 0)."""
    if pairs < 1:
        raise ValueError(f"pairs must be at least 1, got {pairs}")
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    val = int(round(pairs * val_fraction))
    if val == 0 and val_fraction > 0 and pairs >= 2:
        val = 1
    return {"train": pairs - val, "val": val}


def write_synthetic_pairs(out_dir: Path, *, pairs: int, seed: int, val_fraction: float = 0.2, points: int = 4096,
                          max_depth: float = 35.0, size: str | Intrinsics | tuple = "small", overwrite: bool = False,
                          created_by: str = GENERATOR,
                          progress: Callable[[str, int, int], None] | None = None) -> list[Path]:
    """Write ``out_dir/train.h5`` and ``out_dir/val.h5`` (dataset "synthetic"); returns their paths.

    ``progress(split, done, total)`` is called after every pair, skipped ones included."""
    intr = resolve_intrinsics(size, PAIRS_SMALL, PAIRS_FULL)
    sizes = split_sizes(pairs, val_fraction)
    settings = {"generator": GENERATOR, "seed": int(seed), "pairs": int(sizes["train"] + sizes["val"]),
                "points": int(points), "max_depth": float(max_depth),
                "intrinsics": f"{intr.width}x{intr.height} f={intr.focal:g} cx={intr.cx:g} cy={intr.cy:g}"}
    paths = []
    for split in SPLITS:
        path = Path(out_dir) / f"{split}.h5"
        with PairWriter(path, dataset="synthetic", split=split, created_by=created_by, overwrite=overwrite,
                        **settings) as writer:
            for index in range(sizes[split]):
                if f"{index:07d}" not in writer:
                    writer.write(synthetic_pair(seed, split, index, intr=intr, points=points, max_depth=max_depth))
                if progress is not None:
                    progress(split, index + 1, sizes[split])
        paths.append(path)
    return paths
