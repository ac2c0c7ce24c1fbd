"""HPLFlowNet's preprocessed FlyingThings3D and KITTI folders -> HDF5 pairs (`egoflow prep hplflownet`)."""

from data_prep.hplflownet.convert import HplOptions, SplitReport, convert_hplflownet

__all__ = ["HplOptions", "SplitReport", "convert_hplflownet"]
