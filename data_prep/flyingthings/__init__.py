"""FlyingThings3D subset + full-dataset camera data -> schema-v1 HDF5 pairs with relative poses.

Modules: :mod:`.camera` intrinsics, :mod:`.index` subset index <-> full-dataset frame,
:mod:`.poses` relative poses in the HPL frame, :mod:`.backproject` disparity + flow -> clouds,
:mod:`.convert` the driver (worker processes compute, the main process writes),
:mod:`.check_poses` the convention self-check of DATA_SPEC.md §B6, :mod:`.merge` shard files -> one file.
"""
