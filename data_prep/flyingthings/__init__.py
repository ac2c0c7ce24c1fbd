"""FlyingThings3D subset + full-dataset camera data -> schema-v1 HDF5 pairs with relative poses.

:mod:`.index` subset index <-> full-dataset frame (docs/DATA_SPEC.md §B3);
:mod:`.poses` relative poses in the HPL frame (§B5); :mod:`.backproject` disparity + flow -> clouds
(§A3-A5); :mod:`.plan` what a split's run will do, checked before any output exists;
:mod:`.pool` worker processes; :mod:`.convert` the driver;
:mod:`.merge` shard files; :mod:`.check_poses` the convention self-check (§B6).
"""
