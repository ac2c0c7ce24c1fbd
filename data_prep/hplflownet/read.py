"""One HPLFlowNet pair folder -> one schema-v1 PairRecord (pure: reads, checks, converts; writes nothing).

FlyingThings3D: the clouds are stored in Blender camera axes (x right, y up, z backward); the HPL
frame negates x and z (N = diag(-1, 1, -1)), and ``Rt_rel.npy``, a motion in the stored frame,
becomes N·Rt·N. KITTI: the clouds are already in the HPL frame; the published loader's ground
rule (y < -1.4 m in both clouds) and depth cut (z < 35 m in both) are applied here.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
import weakref

import numpy as np

from egoflow.base.protocol import MAX_DEPTH_M
from egoflow.data_prep.camera import BL_TO_HPL, flip_matrix
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.hplflownet.layout import PairFolder
from egoflow.data_prep.io.point_files import load_npy, require_file
from egoflow.data_prep.kitti.ground import PUBLISHED_GROUND_Y, below_height
from egoflow.data_prep.store.schema import PairRecord, all_finite, pose_problems

# Rt_rel.npy is float32: an honest rotation is orthonormal to ~1e-7 there, a wrong matrix is off by
# far more. Accepted matrices are projected onto the nearest rotation before they are stored, so
# the file meets the store's float64 tolerance.
RT_REL_TOL = 1e-4


@dataclass(frozen=True)
class Camera:
    """What a pair stores for the 2-D metrics: P (3, 4) acting on OpenCV coordinates, and (H, W)."""

    proj: np.ndarray
    image_size: tuple[int, int]


@dataclass(frozen=True)
class KittiRule:
    keep_ground: bool = False       # True: keep ground points, store a `ground` mask
    ground_y: float = PUBLISHED_GROUND_Y
    max_depth: float = MAX_DEPTH_M


def load_cloud(path: Path) -> np.ndarray:
    """A stored cloud: float32 (N, 3), N >= 1 (values not yet checked: see read_cloud)."""
    array = load_npy(path)
    if array.dtype != np.float32:
        raise DataFormatError(path, f"dtype {array.dtype}, expected float32")
    if array.ndim != 2 or array.shape[1] != 3 or array.shape[0] == 0:
        raise DataFormatError(path, f"shape {array.shape}, expected (N, 3) with N >= 1")
    return array


class CloudBuffers:
    """Memory for the clouds of the pairs in flight, handed back once a pair is written.

    Each pair's two 3.6 MB clouds in fresh arrays cost ~1800 page faults: malloc returns freed
    blocks that size to the system, so every np.load maps (and the kernel zeroes) new pages, which
    made up a third of an import's time. Reading into memory that earlier pairs used keeps it mapped.
    Safe with reader threads (deque and dict operations are atomic); it holds no more buffers than
    were in flight at once.
    """

    _HEADROOM = 1.25  # clouds differ in size: a buffer serves later pairs up to 25% larger

    def __init__(self):
        self._free: deque[np.ndarray] = deque()
        # weak: a buffer of a pair that was not written (bad input, a rule left no point) is just freed
        self._lent: dict[int, weakref.ref] = {}

    def cloud(self, rows: int) -> np.ndarray:
        """An uninitialised float32 (rows, 3) array, a view of a pooled buffer."""
        try:
            buffer = self._free.popleft()
        except IndexError:
            buffer = None
        if buffer is None or buffer.size < 3 * rows:
            buffer = np.empty(3 * int(rows * self._HEADROOM + 1), dtype=np.float32)
        self._lent[id(buffer)] = weakref.ref(buffer)
        return buffer[:3 * rows].reshape(rows, 3)

    def give_back(self, *arrays: np.ndarray) -> None:
        """Reuse the buffers behind `arrays` (which must not be used afterwards); others are ignored."""
        for array in arrays:
            while array.base is not None:
                array = array.base
            lent = self._lent.pop(id(array), None)
            if lent is not None and lent() is array:
                self._free.append(array)


def read_cloud_into(path: Path, buffers: CloudBuffers) -> np.ndarray:
    """load_cloud, reading the values into a pooled buffer: a .npy is a header and the raw values.
    np.load reads the rare others (format 3.0, Fortran order)."""
    require_file(path)
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            if version not in ((1, 0), (2, 0)):
                return load_cloud(path)
            header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = header(f)
            if dtype != np.float32:
                raise DataFormatError(path, f"dtype {dtype}, expected float32")
            if len(shape) != 2 or shape[1] != 3 or shape[0] == 0:
                raise DataFormatError(path, f"shape {shape}, expected (N, 3) with N >= 1")
            if fortran:
                return load_cloud(path)
            cloud = buffers.cloud(shape[0])
            read = f.readinto(memoryview(cloud.reshape(-1)).cast("B"))
    except DataFormatError:  # a ValueError too, but it already says what is wrong with the file
        raise
    except (OSError, ValueError, EOFError) as err:
        raise DataFormatError(path, f"not a readable .npy array ({err})") from None
    if read != cloud.nbytes:
        buffers.give_back(cloud)
        raise DataFormatError(path, f"not a readable .npy array (truncated: {read} of {cloud.nbytes} bytes)")
    return cloud


def _require_finite(path: Path, array: np.ndarray) -> None:
    bad = int(np.count_nonzero(~np.isfinite(array).all(axis=1)))
    if bad:
        raise DataFormatError(path, f"{bad} row(s) with non-finite values")


def read_cloud(path: Path) -> np.ndarray:
    """A stored cloud: float32 (N, 3), N >= 1, every value finite."""
    array = load_cloud(path)
    if not all_finite(array):
        _require_finite(path, array)
    return array


def read_clouds(folder: PairFolder, check=read_cloud) -> tuple[np.ndarray, np.ndarray]:
    """pc1 and pc2 of a folder, index-aligned (same length), each read with `check`."""
    pc1, pc2 = check(folder.pc1), check(folder.pc2)
    if len(pc1) != len(pc2):
        raise DataFormatError(folder.pc2, f"{len(pc2)} points, but pc1.npy has {len(pc1)} "
                                          "(the clouds must be index-aligned)")
    return pc1, pc2


def read_rt_rel(path: Path) -> np.ndarray:
    """Rt_rel.npy (a rigid 4x4 motion in the stored frame) as the float64 HPL-frame pose N·Rt·N."""
    rt = load_npy(path)
    if rt.dtype.kind != "f" or rt.shape != (4, 4):
        raise DataFormatError(path, f"dtype {rt.dtype}, shape {rt.shape}; expected a floating 4x4 matrix")
    rt = rt.astype(np.float64)
    problems = pose_problems(rt, tol=RT_REL_TOL)
    if problems:
        raise DataFormatError(path, "not a rigid motion: " + "; ".join(problems))
    u, _, vt = np.linalg.svd(rt[:3, :3])
    pose = np.eye(4)
    pose[:3, :3] = u @ vt
    pose[:3, 3] = rt[:3, 3]
    flip = flip_matrix(BL_TO_HPL, homogeneous=True)
    return flip @ pose @ flip


# Rows per block of the sweep below: 96 kB per cloud, so both blocks stay in L2 through its four steps.
_BLOCK_ROWS = 8192


@lru_cache(maxsize=4)
def _sign_bits(signs: tuple[float, ...]) -> np.ndarray:
    """The sign bits to toggle in _BLOCK_ROWS rows of a C-ordered float32 cloud (read-only)."""
    mask = np.tile(np.where(np.asarray(signs) < 0, np.uint32(0x80000000), np.uint32(0)), _BLOCK_ROWS)
    mask.flags.writeable = False
    return mask


def to_hpl_and_flow(folder: PairFolder, pc1: np.ndarray, pc2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pc1, pc2 − pc1) in the HPL frame, computed in place in the clouds' own buffers (np.load gives
    writable arrays of their own), in one sweep of cache-sized blocks: flip, subtract and a
    finiteness test per block, instead of a pass per step over 3.6 MB clouds (~1.5x faster on 300k
    rows, and it leaves the memory bus to the reads and writes). A float32 negation is exactly a
    toggle of its sign bit, so the flip is an XOR with a tiled mask. A finite pc1 and a finite flow
    imply a finite pc2, so pc2 is never tested itself; the sum of squares is NaN or inf as soon as one
    value is (see all_finite), and only then is the exact diagnosis paid for."""
    pc1, pc2 = np.ascontiguousarray(pc1), np.ascontiguousarray(pc2)  # a Fortran-ordered .npy: a copy
    mask = _sign_bits(tuple(float(s) for s in BL_TO_HPL))
    first, second = pc1.reshape(-1), pc2.reshape(-1)
    first_bits, second_bits = first.view(np.uint32), second.view(np.uint32)
    squares = np.float32(0)
    with np.errstate(over="ignore", invalid="ignore"):
        for start in range(0, first.size, mask.size):
            stop = start + mask.size
            bits = mask[:min(stop, first.size) - start]
            np.bitwise_xor(first_bits[start:stop], bits, out=first_bits[start:stop])
            np.bitwise_xor(second_bits[start:stop], bits, out=second_bits[start:stop])
            np.subtract(second[start:stop], first[start:stop], out=second[start:stop])
            squares += np.dot(first[start:stop], first[start:stop]) + np.dot(second[start:stop], second[start:stop])
    if not np.isfinite(squares):
        _require_finite(folder.pc1, pc1)
        read_cloud(folder.pc2)  # pc2's own non-finite rows (its buffer holds the flow now: read it again)
        overflow = int(np.count_nonzero(~np.isfinite(pc2).all(axis=1)))
        if overflow:
            raise DataFormatError(folder.pc2, f"pc2 − pc1 overflows float32 in {overflow} row(s)")
    return pc1, pc2


def flyingthings_record(folder: PairFolder, camera: Camera, buffers: CloudBuffers | None = None) -> PairRecord:
    """pc1 and flow in the HPL frame; `pose` from Rt_rel.npy where the folder has one. With `buffers`
    the clouds are read into its memory (give them back once the record is written)."""
    check = load_cloud if buffers is None else (lambda path: read_cloud_into(path, buffers))
    pc1, flow = to_hpl_and_flow(folder, *read_clouds(folder, check=check))
    pose = read_rt_rel(folder.rt_rel) if folder.rt_rel.is_file() else None
    return PairRecord(folder.pair_id, pc1, flow, folder.source, camera.proj, camera.image_size, pose=pose)


def kitti_record(folder: PairFolder, rule: KittiRule, camera: Camera | None) -> tuple[PairRecord | None, int]:
    """The scene after the depth cut and the ground rule (removed, or marked with keep_ground), and the
    number of points in the file. None when no point is left."""
    pc1, pc2 = read_clouds(folder)
    near = (pc1[:, 2] < rule.max_depth) & (pc2[:, 2] < rule.max_depth)
    ground = below_height(pc1, pc2, rule.ground_y)
    keep = near if rule.keep_ground else near & ~ground
    kept = np.flatnonzero(keep)
    if len(kept) == 0:
        return None, len(pc1)
    pc1_kept = pc1.take(kept, axis=0)
    flow = np.subtract(pc2.take(kept, axis=0), pc1_kept)
    masks = {"ground": ground[kept]} if rule.keep_ground else {}
    record = PairRecord(folder.pair_id, pc1_kept, flow, folder.source,
                        None if camera is None else camera.proj, None if camera is None else camera.image_size,
                        masks=masks)
    return record, len(pc1)
