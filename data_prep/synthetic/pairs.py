"""Schema-v1 HDF5 pairs rendered straight from random scenes of one kind (street or flyingthings).

Every pair is its own scene, drawn from ``default_rng([seed, split, index])``: the same seed gives
the same file, a rerun skips the pairs already written, and train and val never share a scene.
Points are kept as the FlyingThings3D conversion keeps them (visible in both frames, depth <
``max_depth`` in both), then ``points`` of them are sampled. Each kind has its own image size and
point count: flyingthings pairs are rendered at 320x180 and keep 32768 points, so that the
published protocol's 8192 points per cloud, drawn independently from pc1 and pc2, correspond for
only about a quarter of them (FlyingThings3D itself has 38k-336k points per pair).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.store.schema import PairRecord
from egoflow.data_prep.store.writer import PairWriter, file_attributes
from egoflow.data_prep.store.output_set import OutputSet
from egoflow.data_prep.synthetic.camera import Intrinsics
from egoflow.data_prep.synthetic.flyingthings_tree import resolve_intrinsics
from egoflow.data_prep.synthetic.layouts import Scene
from egoflow.data_prep.synthetic.poses import CV_TO_HPL, relative_pose_hpl, rows_times
from egoflow.data_prep.synthetic.render import FlowTruth, scene_flow
from egoflow.data_prep.synthetic.scenes import scene_layout

# 160x90 keeps the FlyingThings3D field of view (f = 1050 at 960 px) with ~14k pixels per view.
PAIRS_SMALL = Intrinsics(160, 90, 175.0, 79.5, 44.5)
PAIRS_FULL = Intrinsics(960, 540, 1050.0, 479.5, 269.5)
# The same field of view at 320x180: 57.6k pixels, of which typically 25-40k survive occlusion and the 35 m cut.
FLYING_SMALL = Intrinsics(320, 180, 350.0, 159.5, 89.5)
SPLITS = ("train", "val")
PROTOCOL_POINTS = 8192  # what the published evaluation samples from each cloud
MAX_DRAWS = 50
GENERATOR = "egoflow.synthetic.pairs v1"


@dataclass(frozen=True)
class PairDefaults:
    """What a scene kind's pairs default to; ``generator`` names the kind in the file (a resume
    with another kind is refused as changed settings)."""

    small: Intrinsics
    points: int
    generator: str
    min_points: int = 0  # scenes keeping fewer points are redrawn (see synthetic_pair)


PAIR_DEFAULTS = {
    "street": PairDefaults(PAIRS_SMALL, 4096, GENERATOR),
    "flyingthings": PairDefaults(FLYING_SMALL, 32768, "egoflow.synthetic.flyingthings v1", min_points=PROTOCOL_POINTS),
}


def pair_defaults(scenes: str) -> PairDefaults:
    scene_layout(scenes)  # the one place that names the kinds and rejects others
    return PAIR_DEFAULTS[scenes]


def projection(intr: Intrinsics) -> np.ndarray:
    """P with [u, v, 1]ᵀ ∝ P·[S·p; 1] (docs/DESIGN.md ``proj``)."""
    return np.hstack([intr.matrix, np.zeros((3, 1))])


@dataclass
class RenderedPair:
    """A pair's scene, its exact flow truth and the pixels kept (flat indices, sorted)."""

    scene: Scene
    truth: FlowTruth
    chosen: np.ndarray
    intr: Intrinsics


def render_pair(seed: int, split: str, index: int, *, scenes: str = "street", intr: Intrinsics | None = None,
                points: int | None = None, max_depth: float = MAX_DEPTH_M) -> RenderedPair:
    """The scene of one pair and the ≤ ``points`` pixels it keeps; see ``synthetic_pair``."""
    defaults = pair_defaults(scenes)
    intr = defaults.small if intr is None else intr
    points = defaults.points if points is None else points
    layout = scene_layout(scenes)
    rng = np.random.default_rng([seed, SPLITS.index(split), index])
    for _ in range(MAX_DRAWS):
        scene: Scene = layout(rng, 1.0)
        truth = scene_flow(scene.world, intr, 0.0, scene.camera.c2w(0.0), scene.camera.c2w(1.0))
        keep = (truth.view.hit.ravel() & ~truth.occluded.ravel()
                & (truth.cv1.reshape(-1, 3)[:, 2] < max_depth) & (truth.cv2.reshape(-1, 3)[:, 2] < max_depth))
        chosen = np.flatnonzero(keep)
        if chosen.size >= min(defaults.min_points, points):
            break
    else:
        raise DataFormatError(None, f"{split} pair {index}: no {scenes} scene in {MAX_DRAWS} draws keeps "
                                    f"{min(defaults.min_points, points)} points at {intr.width}x{intr.height}; "
                                    "ask for fewer --points or a larger --size")
    if chosen.size > points:
        chosen = np.sort(rng.choice(chosen, points, replace=False))
    return RenderedPair(scene, truth, chosen, intr)


def synthetic_pair(seed: int, split: str, index: int, *, scenes: str = "street", intr: Intrinsics | None = None,
                   points: int | None = None, max_depth: float = MAX_DEPTH_M) -> PairRecord:
    """One pair: pc1, flow (HPL frame), exact pose, and ``static`` (True off the moving objects).

    ``intr`` and ``points`` default to the scene kind's; fewer than ``points`` points are kept when
    fewer pass the masks. A kind with ``min_points`` redraws a scene (from the same generator, so
    still deterministic) that keeps fewer than min(min_points, points)."""
    rendered = render_pair(seed, split, index, scenes=scenes, intr=intr, points=points, max_depth=max_depth)
    truth, chosen, intr, camera = rendered.truth, rendered.chosen, rendered.intr, rendered.scene.camera
    pc1 = rows_times(truth.cv1.reshape(-1, 3)[chosen], CV_TO_HPL.T)
    pc2 = rows_times(truth.cv2.reshape(-1, 3)[chosen], CV_TO_HPL.T)
    return PairRecord(
        pair_id=f"{index:07d}",
        pc1=pc1.astype(np.float32),
        flow=(pc2 - pc1).astype(np.float32),
        source=f"synthetic seed {seed} {split} scene {index} frame 0->1",
        proj=projection(intr),
        image_size=(intr.height, intr.width),
        pose=relative_pose_hpl(camera.c2w(0.0), camera.c2w(1.0)),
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


def empty_splits(pairs: int, val_fraction: float) -> list[str]:
    """The splits ``pairs`` leave without a pair (val may be empty only when ``val_fraction`` is 0)."""
    sizes = split_sizes(pairs, val_fraction)
    return [split for split, n in sizes.items() if n == 0 and not (split == "val" and val_fraction == 0)]


def too_few_pairs(pairs: int, val_fraction: float) -> str:
    files = " and ".join(f"{split}.h5" for split in empty_splits(pairs, val_fraction))
    return (f"{pairs} pair(s) with --val-fraction {val_fraction:g} leave {files} without a pair (give more "
            "pairs, or --val-fraction 0 for train.h5 alone)")


def write_synthetic_pairs(out_dir: Path, *, pairs: int, seed: int, scenes: str = "street", val_fraction: float = 0.2,
                          points: int | None = None, max_depth: float = MAX_DEPTH_M, size: str | Intrinsics | tuple = "small",
                          overwrite: bool = False, created_by: str = GENERATOR,
                          progress: Callable[[str, int, int], None] | None = None,
                          notice: Callable[[str], None] | None = None) -> list[Path]:
    """Write ``out_dir/train.h5`` and ``out_dir/val.h5`` (dataset "synthetic"); returns their paths.

    ``val_fraction=0`` writes train.h5 alone; any other split that would get no pair is refused (a
    file with no pairs is one every reader refuses). ``points`` defaults to the scene kind's.
    ``progress(split, done, total)`` is called after every pair, skipped ones included; ``notice(line)``
    hears of leftovers in ``out_dir`` (:class:`OutputSet`)."""
    defaults = pair_defaults(scenes)
    intr = resolve_intrinsics(size, defaults.small, PAIRS_FULL)
    points = defaults.points if points is None else points
    sizes = split_sizes(pairs, val_fraction)
    if empty_splits(pairs, val_fraction):
        raise DataFormatError(out_dir, too_few_pairs(pairs, val_fraction))
    settings = {"generator": defaults.generator, "seed": int(seed), "pairs": int(sizes["train"] + sizes["val"]),
                "points": int(points), "max_depth": float(max_depth),
                "intrinsics": f"{intr.width}x{intr.height} f={intr.focal:g} cx={intr.cx:g} cy={intr.cy:g}"}
    # the split sizes are part of what the files hold: a rerun with another val_fraction is another data set
    settings["split_pairs"] = "/".join(str(sizes[split]) for split in SPLITS)
    paths = {Path(out_dir) / f"{split}.h5": split for split in SPLITS if sizes[split]}
    with OutputSet({path: file_attributes(dataset="synthetic", split=split, **settings)
                    for path, split in paths.items()}, overwrite=overwrite, notice=notice):
        for path, split in paths.items():
            with PairWriter(path, dataset="synthetic", split=split, created_by=created_by, overwrite=overwrite,
                            **settings) as writer:
                for index in range(sizes[split]):
                    if f"{index:07d}" not in writer:
                        writer.write(synthetic_pair(seed, split, index, scenes=scenes, intr=intr, points=points,
                                                    max_depth=max_depth))
                    if progress is not None:
                        progress(split, index + 1, sizes[split])
    return list(paths)
