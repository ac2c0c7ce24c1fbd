"""KITTI Scene Flow 2015 -> HDF5 pairs: scene selection, back-projection, ego-motion, ground (docs/DATA_SPEC.md §C)."""

from data_prep.kitti.convert import GroundRule, KittiOptions, convert_kitti, convert_scene
from data_prep.kitti.scenes import KEPT_SCENES

__all__ = ["GroundRule", "KittiOptions", "convert_kitti", "convert_scene", "KEPT_SCENES"]
