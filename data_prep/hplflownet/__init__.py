"""HPLFlowNet's preprocessed FlyingThings3D and KITTI folders -> HDF5 pairs (`egoflow prep hplflownet`).

:mod:`.convert` the driver (``convert_hplflownet``).
"""
