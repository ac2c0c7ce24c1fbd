"""Synthetic scenes with exact ground truth: analytic worlds, ray casting, raw-format trees, HDF5 pairs.

``render_flyingthings_tree`` (:mod:`.flyingthings_tree`) and ``render_kitti_tree`` (:mod:`.kitti_tree`)
write trees in the datasets' own file formats (docs/DATA_SPEC.md §D); ``write_synthetic_pairs``
(:mod:`.pairs`) writes schema-v1 HDF5 pairs directly.
"""
