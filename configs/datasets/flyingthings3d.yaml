# FlyingThings3D subset (DispNet/FlowNet2.0), 960x540: docs/DATA_SPEC.md §A3, §A5.
# Used by `egoflow prep flyingthings` (the default --preset).
camera:
  focal: 1050.0     # pixels (35 mm virtual lens)
  cx: 479.5
  cy: 269.5
  baseline: 1.0     # scene units; subset disparities are d = -focal * baseline / Z
# max_depth: keep points with 0 < Z < max_depth in both clouds; unset, the published cut
# (egoflow/base/protocol.py)
# HDF5 codec of pc1/flow: none, lzf, gzip or gzip1..9, optionally +shuffle. The main process
# compresses, so this bounds pairs/s: none is fastest (24 bytes per point, as the reference's
# .npy clouds); lzf+shuffle saves ~35 % for ~2.6x the CPU (see `egoflow bench prep_flyingthings`).
compression: none
