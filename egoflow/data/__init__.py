"""The training data pipeline over schema-v1 HDF5 pair files."""

from egoflow.data.dataset import PairDataset, collate_pairs
from egoflow.data.datamodule import PairDataModule

__all__ = ["PairDataset", "PairDataModule", "collate_pairs"]
