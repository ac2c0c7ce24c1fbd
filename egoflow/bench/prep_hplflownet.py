"""`egoflow bench prep_hplflownet`: importing HPLFlowNet's FlyingThings3D folders, beside a bare read.

The import is a copy, so its baseline is the least any importer must do: ``np.load`` of the same
pc1.npy, pc2.npy and Rt_rel.npy files, in the same run, from the same place: the warm page
cache, then the disk (every input file flushed and evicted with posix_fadvise before each pass,
as a real 100 GB tree that does not fit in memory is read). Rows per place:
that bare read, then whole runs of the command's converter (read, check, flip into the HPL frame,
flow = pc2 − pc1, write ``train.h5`` uncompressed) with 0, 1 and 2 reader threads, as pairs/s
and input MB/s; the ratio is ours / bare (goal >= 0.7).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from egoflow.data_prep.hplflownet.convert import HplOptions, convert_hplflownet
from egoflow.data_prep.hplflownet.layout import pair_folders
from egoflow.bench.rows import BenchRow
from egoflow.bench.timing import median_time

BASELINE = "bare np.load of the same files, same run"


def write_tree(root: Path, pairs: int, points: int, seed: int = 0) -> None:
    """A FlyingThings3D_subset_processed_35m-like train split: stored frame, z in [-35, 0), Rt_rel."""
    rng = np.random.default_rng(seed)
    for i in range(pairs):
        folder = root / "train" / f"{i:07d}"
        folder.mkdir(parents=True)
        pc1 = np.column_stack([rng.uniform(-20, 20, points), rng.uniform(-10, 10, points),
                               rng.uniform(-35, -1, points)]).astype(np.float32)
        rt = np.eye(4, dtype=np.float32)
        rt[2, 3] = -0.5
        np.save(folder / "pc1.npy", pc1)
        np.save(folder / "pc2.npy", pc1 + rt[:3, 3])
        np.save(folder / "Rt_rel.npy", rt)
    (root / "val").mkdir()


def _evict(files: list[Path]) -> None:
    """Drop the files' pages from the page cache (flushed first), so the next read comes from disk."""
    for path in files:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)


def _bare_read(root: Path) -> None:
    for folder in pair_folders(root, "flyingthings3d", "train"):
        for path in (folder.pc1, folder.pc2, folder.rt_rel):
            np.load(path)


def _bare_copy(root: Path, out: Path) -> None:
    """np.load + np.save of the same files: the floor of any copy (writing costs more than reading)."""
    out.mkdir(exist_ok=True)
    for folder in pair_folders(root, "flyingthings3d", "train"):
        for path in (folder.pc1, folder.pc2, folder.rt_rel):
            np.save(out / f"{folder.pair_id}_{path.name}", np.load(path))


def run(device: str = "cpu", repeats: int = 3, quick: bool = False) -> list[BenchRow]:
    """Medians over `repeats` passes over the tree (after one warm-up pass of each), from the warm page
    cache and from disk (inputs evicted before every pass; bare read and import alike)."""
    pairs, points = (4, 50_000) if quick else (8, 300_000)
    rows = []
    with tempfile.TemporaryDirectory(prefix="egoflow-bench-hpl-") as tmp:
        root = Path(tmp) / "FlyingThings3D_subset_processed_35m"
        write_tree(root, pairs, points)
        files = sorted(root.rglob("*.npy"))
        megabytes = sum(p.stat().st_size for p in files) / 1e6
        for cold in (False, True):
            cache = "from disk (evicted)" if cold else "warm page cache"
            evict = (lambda: _evict(files)) if cold else None
            bare = median_time(lambda: _bare_read(root), repeats, setup=evict).wall_s
            rows.append(BenchRow(f"bare np.load, {pairs} pairs of {points} points, {cache}", pairs / bare,
                                 "pairs/s", higher_is_better=True, notes=f"{megabytes / bare:.0f} MB/s"))
            copy = median_time(lambda: _bare_copy(root, Path(tmp) / "copy"), repeats, setup=evict).wall_s
            rows.append(BenchRow(f"  bare copy (np.load + np.save), {cache}", pairs / copy, "pairs/s", pairs / bare,
                                 BASELINE, higher_is_better=True,
                                 notes=f"{megabytes / copy:.0f} MB/s: the floor of any importer that writes"))
            for workers in (0, 1, 2):
                options = HplOptions(root=root, dataset="flyingthings3d", out=Path(tmp) / "out", workers=workers,
                                     overwrite=True)
                convert = lambda: convert_hplflownet(options, created_by="bench")  # noqa: E731
                seconds = median_time(convert, repeats, setup=evict).wall_s
                rows.append(BenchRow(f"  prep hplflownet, {workers} reader thread(s), {cache}", pairs / seconds,
                                     "pairs/s", pairs / bare, BASELINE, higher_is_better=True,
                                     notes=f"{megabytes / seconds:.0f} MB/s (bare {megabytes / bare:.0f} MB/s); "
                                           "check + flip + flow + uncompressed HDF5 write"))
    return rows
