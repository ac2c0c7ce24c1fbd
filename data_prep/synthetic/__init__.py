"""Synthetic scenes with exact ground truth: analytic worlds, ray casting, raw-format trees, HDF5 pairs.

``render_flyingthings_tree`` and ``render_kitti_tree`` write trees in the datasets' own file formats
(docs/DATA_SPEC.md §D); ``write_synthetic_pairs`` writes schema-v1 HDF5 pairs directly.
"""

from data_prep.synthetic.flyingthings_tree import FlyingThingsTruth, SubsetFrame, render_flyingthings_tree
from data_prep.synthetic.kitti_tree import KittiScene, KittiTruth, render_kitti_tree
from data_prep.synthetic.pairs import synthetic_pair, write_synthetic_pairs
from data_prep.synthetic.prepare import prepare_pairs, prepare_tree
from data_prep.synthetic.scenes import SCENE_LAYOUTS

__all__ = ["SCENE_LAYOUTS", "FlyingThingsTruth", "KittiScene", "KittiTruth", "SubsetFrame", "prepare_pairs",
           "prepare_tree", "render_flyingthings_tree", "render_kitti_tree", "synthetic_pair", "write_synthetic_pairs"]
