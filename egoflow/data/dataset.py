"""One training / evaluation sample per HDF5 pair, following the published protocol.

Per pair: depth filter (pc1, its flow target and pc2 nearer than ``max_depth``), then
``num_points`` drawn from pc1 with their flow and, independently, ``num_points`` from pc2
(pc2 = pc1 + flow when the file has no pc2), so the two clouds share no correspondence — the
published protocol (HPLFlowNet's ``NO_CORR``) at 8192 points, for training and evaluation alike.
A cloud with fewer points than ``num_points`` keeps all of them: evaluation uses exactly those (the
reference's ``allow_less_points``, so evaluation runs at batch size 1); training repeats random
points on top of every point once, since a batch needs equal sizes. ``num_points=None`` keeps every
point (not the published protocol). The non-rigid target is pc1 + flow − (R·pc1 + t) when a pose exists. Pairs without flow
(unlabelled, pc2 stored) have ``has_flow`` False and zero placeholders for the flow targets.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional, Sequence

import torch
from torch.utils.data import Dataset, get_worker_info

from egoflow.base.errors import EgoflowError
from egoflow.data_prep.errors import DataFormatError
from egoflow.data_prep.store.reader import PairStore
from egoflow.data.augment import augment
from egoflow.data.config import AugmentSchema


# The key of a "sample" that is a DataFormatError's (path, problem), read in a DataLoader worker process.
WORKER_ERROR = "data_error"


class UnlabelledDataError(EgoflowError, ValueError):
    """Ground-truth flow asked of a pair that has none (unlabelled data serves self-supervision only)."""


@dataclass(frozen=True)
class SamplingConfig:
    """How one split is sampled; no defaults here: egoflow.training.run builds it from the run's validated
    ``data`` section (egoflow.data.config), whose defaults are the only ones."""

    num_points: Optional[int]       # per cloud; None: every point
    max_depth: float                # the depth cut (m)
    stride: int                     # use every stride-th pair
    augment: Optional[AugmentSchema]
    keep_rigid: bool                # no non-rigid augmentation (pose supervised)
    seed: int


def evaluation_sampling(num_points: Optional[int], max_depth: float, seed: int) -> SamplingConfig:
    """The evaluation protocol at these settings: every pair, no augmentation."""
    return SamplingConfig(num_points=num_points, max_depth=max_depth, stride=1, augment=None, keep_rigid=True,
                          seed=seed)


class PairDataset(Dataset):
    """Samples of one or several schema-v1 files; each DataLoader worker opens its own HDF5 handles."""

    def __init__(self, paths: Sequence[Path | str], cfg: SamplingConfig, train: bool):
        self.cfg, self.train = cfg, train
        self.stores = [PairStore(p) for p in paths]
        self.index = [(s, pid) for s, store in enumerate(self.stores) for pid in store.ids][:: cfg.stride]
        if not self.index:
            raise DataFormatError(", ".join(map(str, paths)), "no pairs to sample")

    def __len__(self) -> int:
        return len(self.index)

    def __iter__(self) -> Iterator[dict]:
        """Every sample, by index. Python's fallback iteration over ``__getitem__`` stops at the first
        IndexError, so a malformed pair in the middle of a file would read as the end of the data."""
        for i in range(len(self)):
            try:
                yield self[i]
            except EgoflowError:
                raise
            except (IndexError, ValueError, RuntimeError) as err:  # numpy's and torch's shape errors: arrays
                # of this pair that the sampling cannot use
                raise DataFormatError(None, f"{self.pair_name(i)} (pair {i} of {len(self)}): cannot be read as a "
                                            f"sample ({err})") from err

    def pair_name(self, i: int) -> str:
        """``FILE: pair ID`` of sample ``i``, as errors about one pair name it."""
        store_i, pair_id = self.index[i]
        return f"{self.stores[store_i].path}: pair {pair_id}"

    def _generator(self, i: int) -> torch.Generator | None:
        # Training draws from the global torch RNG, which `seed_everything(workers=True)` seeds per worker and
        # which advances across epochs; evaluation draws are fixed per pair so every run scores the same points.
        if self.train:
            return None
        return torch.Generator().manual_seed(self.cfg.seed * 1_000_003 + i)

    def __getitem__(self, i: int) -> dict:
        if get_worker_info() is None:
            return self._sample(i)
        try:
            return self._sample(i)
        except DataFormatError as err:  # from a worker, torch would pass it on as a traceback's text alone
            return {WORKER_ERROR: (err.path, err.problem)}

    def _sample(self, i: int) -> dict:
        store_i, pair_id = self.index[i]
        rec = self.stores[store_i][pair_id]
        g = self._generator(i)
        pc1 = torch.from_numpy(rec.pc1).float()
        labelled = rec.flow is not None  # unlabelled pairs (pc2 only) serve self-supervised training
        flow = torch.from_numpy(rec.flow).float() if labelled else torch.zeros_like(pc1)
        pc2 = torch.from_numpy(rec.pc2).float() if rec.pc2 is not None else pc1 + flow
        pose = torch.from_numpy(rec.pose).double() if rec.pose is not None else None

        # Depth filter on whole frames (~300k points): z only, elementwise; indices, not copies, until sampling.
        depth = self.cfg.max_depth
        z1 = pc1[:, 2]
        keep1 = z1 < depth
        if labelled:
            keep1 &= z1 + flow[:, 2] < depth
        if pose is not None:
            r = pose[2].float()  # depth of R·pc1 + t: the third row only
            keep1 &= pc1[:, 0] * r[0] + pc1[:, 1] * r[1] + z1 * r[2] + r[3] < depth
        near1, near2 = keep1.nonzero().squeeze(1), (pc2[:, 2] < depth).nonzero().squeeze(1)
        if len(near1) == 0 or len(near2) == 0:
            raise DataFormatError(self.stores[store_i].path, f"pair {pair_id}: no point nearer than {depth} m")

        idx1, idx2 = near1[self._draw(len(near1), g)], near2[self._draw(len(near2), g)]
        sample = {"pc1": pc1[idx1], "flow": flow[idx1], "pc2": pc2[idx2], "pose": pose}
        if self.train and self.cfg.augment is not None:
            sample = augment(sample, self.cfg.augment, g, keep_rigid=self.cfg.keep_rigid)

        out = {
            "pc1": sample["pc1"], "pc2": sample["pc2"], "flow": sample["flow"],
            # pairs without a camera (a KITTI import without calibration) get a NaN placeholder
            # so batches still stack; `has_proj` tells the 2-D metrics to skip them
            "proj": (torch.from_numpy(rec.proj).double() if rec.proj is not None
                     else torch.full((3, 4), float("nan"), dtype=torch.float64)),
            "has_proj": torch.tensor(rec.proj is not None),
            "has_pose": torch.tensor(pose is not None),
            "has_flow": torch.tensor(labelled),
            "pose": (sample["pose"] if pose is not None else torch.eye(4, dtype=torch.float64)).float(),
            "pair_id": pair_id,
        }
        R, t = out["pose"][:3, :3], out["pose"][:3, 3]
        out["flow_nonrigid"] = out["pc1"] + out["flow"] - (out["pc1"] @ R.T + t)
        return out

    def _draw(self, n: int, g: torch.Generator | None) -> torch.Tensor:
        return draw_indices(n, self.cfg.num_points, g, train=self.train)


def draw_indices(n: int, want: Optional[int], g: torch.Generator | None, train: bool = False) -> torch.Tensor:
    """Which of a cloud's n points the protocol uses: ``want`` of them at random, all of them when there
    are fewer (evaluation) or all plus random repeats (training, whose batches need equal sizes); all
    for ``want`` None."""
    if want is None or (n < want and not train):
        return torch.arange(n)
    if n >= want:
        return torch.randperm(n, generator=g)[:want]
    return torch.cat([torch.arange(n), torch.randint(n, (want - n,), generator=g)])


def collate_pairs(samples: list[dict]) -> dict:
    """Stack tensors (equal point counts), keep pair ids as a list; a pair a worker could not read makes the
    batch that error (raised in the main process by :meth:`PairDataModule.on_before_batch_transfer`)."""
    failed = next((s for s in samples if WORKER_ERROR in s), None)
    if failed is not None:
        return failed
    out = {k: torch.stack([s[k] for s in samples]) for k in samples[0] if k != "pair_id"}
    out["pair_id"] = [s["pair_id"] for s in samples]
    return out
