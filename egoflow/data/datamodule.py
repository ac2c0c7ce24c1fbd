"""LightningDataModule over schema-v1 files: the data side, separate from the science."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import lightning as L
from torch.utils.data import DataLoader

from egoflow.data_prep.errors import DataFormatError
from egoflow.data.dataset import WORKER_ERROR, PairDataset, SamplingConfig, collate_pairs


class PairDataModule(L.LightningDataModule):
    def __init__(
        self,
        train: Sequence[Path | str] = (),
        val: Sequence[Path | str] = (),
        test: Sequence[Path | str] = (),
        *,
        train_sampling: SamplingConfig,
        eval_sampling: SamplingConfig,
        batch_size: int,
        eval_batch_size: int,
        num_workers: int,
    ):
        super().__init__()
        self.paths = {"train": list(train), "val": list(val), "test": list(test)}
        self.train_sampling, self.eval_sampling = train_sampling, eval_sampling
        self.batch_size, self.eval_batch_size, self.num_workers = batch_size, eval_batch_size, num_workers
        self.datasets: dict[str, PairDataset] = {}

    def setup(self, stage: Optional[str] = None) -> None:
        for split, paths in self.paths.items():
            if paths and split not in self.datasets:
                sampling = self.train_sampling if split == "train" else self.eval_sampling
                self.datasets[split] = PairDataset(paths, sampling, train=split == "train")

    def on_before_batch_transfer(self, batch, dataloader_idx: int):
        """A pair a worker process could not read: its one-line error, raised here in the main process."""
        if isinstance(batch, dict) and WORKER_ERROR in batch:
            raise DataFormatError(*batch[WORKER_ERROR])
        return batch

    def _loader(self, split: str, batch_size: int, shuffle: bool) -> DataLoader:
        return DataLoader(self.datasets[split], batch_size=batch_size, shuffle=shuffle,
                          num_workers=self.num_workers, collate_fn=collate_pairs,
                          persistent_workers=self.num_workers > 0, drop_last=shuffle)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", self.batch_size, shuffle=True)

    def val_dataloader(self) -> DataLoader | list:
        # No validation files: an empty list, which Lightning skips (overfit_batches still asks for one).
        if "val" not in self.datasets:
            return []
        return self._loader("val", self.eval_batch_size, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", self.eval_batch_size, shuffle=False)
