"""Readers and writers of the raw dataset formats (FlyingThings3D subset, KITTI Scene Flow 2015).

Every reader raises ``data_prep.errors.DataFormatError`` naming the file and the problem; writers
refuse input their format cannot represent and write atomically.
"""

from data_prep.io.calib import read_calib_cam_to_cam, write_calib_cam_to_cam
from data_prep.io.camera_data import CameraFrame, read_camera_data, write_camera_data
from data_prep.io.flo import read_flo, write_flo
from data_prep.io.kitti_png import read_kitti_disparity, read_kitti_flow, write_kitti_disparity, write_kitti_flow
from data_prep.io.label_png import read_obj_map, read_occlusion, write_obj_map, write_occlusion
from data_prep.io.pfm import read_pfm, write_pfm
from data_prep.io.rgb_png import read_rgb, write_rgb
from data_prep.io.train_mapping import kept_scene_indices, read_train_mapping
from data_prep.io.unused_files import UnusedEntry, read_unused_files, write_unused_files

__all__ = [
    "CameraFrame",
    "UnusedEntry",
    "kept_scene_indices",
    "read_calib_cam_to_cam",
    "read_camera_data",
    "read_flo",
    "read_kitti_disparity",
    "read_kitti_flow",
    "read_obj_map",
    "read_occlusion",
    "read_pfm",
    "read_rgb",
    "read_train_mapping",
    "read_unused_files",
    "write_calib_cam_to_cam",
    "write_camera_data",
    "write_flo",
    "write_kitti_disparity",
    "write_kitti_flow",
    "write_obj_map",
    "write_occlusion",
    "write_pfm",
    "write_rgb",
    "write_unused_files",
]
