"""Synthetic scenes with exact ground truth: analytic worlds, ray casting, raw-format trees, HDF5 pairs."""
