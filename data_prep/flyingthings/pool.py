"""Worker processes that read and back-project pairs, handing the clouds to the main process.

A 960x540 pair is ~9 MB of points. Pickling it through the pool's pipe cost as much CPU as computing
it, so each worker puts its clouds into a shared-memory block named after the run and the subset
index, and the main process maps the block, writes it and unlinks it. At most ``window`` results are
in flight, so a main process slower than its workers never piles up pairs in memory, and blocks of
results not yet taken are unlinked when the run stops (normally, on an error or on Ctrl-C).
"""

from __future__ import annotations

import multiprocessing
import os
import secrets
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory
from pathlib import Path

import numpy as np

from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.flyingthings.backproject import Cloud, backproject, read_raw_pair
from egoflow.data_prep.camera import Intrinsics
from egoflow.base.allocator import keep_freed_memory


@dataclass
class Computed:
    """One pair's result in the main process: a cloud, or the bad-input error of its files."""

    index: int
    cloud: Cloud | None = None
    error: DataFormatError | None = None
    _block: shared_memory.SharedMemory | None = None

    def release(self) -> None:
        """Drop the cloud and free its shared-memory block (call once the pair is written)."""
        self.cloud = None
        if self._block is not None:
            block, self._block = self._block, None
            try:
                block.close()
            except BufferError:
                pass  # a view of it is still alive somewhere; the mapping goes when that view does
            block.unlink()


# Freed heap a worker keeps: glibc's defaults fault in ~2300 pages per 960x540 pair, a third of the
# back-projection time. A pair peaks near 40 MiB (docs/performance.md) and each of the --workers
# processes keeps its own, so less than a training process keeps (egoflow/allocator.py).
WORKER_TRIM_THRESHOLD = 512 << 20

_state: tuple[Path, Intrinsics, float, str] | None = None


def _init(split_dir: Path, camera: Intrinsics, max_depth: float, prefix: str) -> None:
    global _state
    _state = (split_dir, camera, max_depth, prefix)
    keep_freed_memory(WORKER_TRIM_THRESHOLD)


def compute(split_dir: Path, camera: Intrinsics, max_depth: float, index: int) -> Cloud:
    """Read and back-project one pair here; bad input raises DataFormatError."""
    return backproject(read_raw_pair(split_dir, index), camera, max_depth)


@dataclass(frozen=True)
class SharedCloud:
    """What a worker hands back: the clouds themselves wait in the block named prefix + index."""

    index: int
    points: int
    image_size: tuple[int, int]
    counts: dict[str, int]


def _compute_shared(index: int) -> SharedCloud:
    """In a worker: compute one pair into its shared-memory block. A DataFormatError is raised as
    it is (it pickles), and the pool re-raises it in the main process for this index."""
    split_dir, camera, max_depth, prefix = _state
    cloud = compute(split_dir, camera, max_depth, index)
    points = len(cloud.pc1)
    block = shared_memory.SharedMemory(name=f"{prefix}{index}", create=True, size=max(points, 1) * 24)
    try:
        view = np.ndarray((2, points, 3), dtype=np.float32, buffer=block.buf)
        view[0], view[1] = cloud.pc1, cloud.flow
        del view
    finally:
        block.close()
    # The main process unlinks the block; the worker must not (its resource tracker would at exit).
    resource_tracker.unregister(block._name, "shared_memory")  # noqa: SLF001 (3.13 has track=False)
    return SharedCloud(index, points, cloud.image_size, cloud.counts)


def _take(prefix: str, shared: SharedCloud) -> Computed:
    block = shared_memory.SharedMemory(name=f"{prefix}{shared.index}")
    arrays = np.ndarray((2, shared.points, 3), dtype=np.float32, buffer=block.buf)
    return Computed(shared.index, Cloud(arrays[0], arrays[1], shared.image_size, shared.counts), _block=block)


def _outcome(index: int, produce: Callable[[], Computed]) -> Computed:
    """``produce()``, or the bad input of pair ``index`` as a result (the caller decides: skip or stop)."""
    try:
        return produce()
    except DataFormatError as err:
        return Computed(index, error=err)


def _unlink_if_present(name: str) -> None:
    try:
        block = shared_memory.SharedMemory(name=name)
    except FileNotFoundError:
        return
    block.close()
    block.unlink()


def computed_pairs(split_dir: Path, camera: Intrinsics, max_depth: float, indices: list[int],
                   workers: int) -> Iterator[Computed]:
    """Results in the order of ``indices``, from ``workers`` processes (0: computed here).
    The caller releases each result after writing it."""
    if workers <= 0 or not indices:
        keep_freed_memory(WORKER_TRIM_THRESHOLD)
        for index in indices:
            yield _outcome(index, lambda: Computed(index, compute(split_dir, camera, max_depth, index)))
        return
    prefix = f"egoflow-ft-{os.getpid()}-{secrets.token_hex(3)}-"
    in_flight = 2 * workers + 2
    window = threading.Semaphore(in_flight)
    stop = threading.Event()
    taken: set[int] = set()

    def feed() -> Iterator[int]:  # runs in the pool's task thread: blocks while the window is full
        for index in indices:
            window.acquire()
            if stop.is_set():
                return
            yield index

    # fork where the platform has it: workers start in milliseconds and inherit the imports.
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else None
    pool = multiprocessing.get_context(method).Pool(
        min(workers, len(indices)), initializer=_init, initargs=(split_dir, camera, max_depth, prefix))
    try:
        # imap keeps the order of `indices`, and after a task's exception its next() goes on
        # with the following tasks.
        results = pool.imap(_compute_shared, feed())
        for index in indices:
            computed = _outcome(index, lambda: _take(prefix, next(results)))
            taken.add(index)
            window.release()
            yield computed
    finally:
        stop.set()
        window.release(in_flight)  # wake the feeder, or the pool cannot join its task thread
        pool.terminate()
        pool.join()
        for index in indices:  # blocks of results computed but never taken
            if index not in taken:
                _unlink_if_present(f"{prefix}{index}")
