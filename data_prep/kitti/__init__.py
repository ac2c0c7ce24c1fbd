"""KITTI Scene Flow 2015 -> HDF5 pairs: scene selection, back-projection, ego-motion, ground (docs/DATA_SPEC.md §C).

:mod:`.convert` the driver (``convert_kitti``); :mod:`.scenes` and :mod:`.selection` which scenes;
:mod:`.backproject` the clouds; :mod:`.rigid_fit` the ego-motion; :mod:`.ground` the ground; :mod:`.report` the summary.
"""
