"""The training data pipeline over schema-v1 HDF5 pair files: :mod:`.dataset` one sample per pair
(``PairDataset``), :mod:`.augment` the augmentation, :mod:`.datamodule` the Lightning DataModule."""
