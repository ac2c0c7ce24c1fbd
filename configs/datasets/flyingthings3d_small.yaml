# The small synthetic FlyingThings3D tree (96x54) of `egoflow prep synthetic --raw flyingthings`:
# the real camera scaled by 1/10 (docs/DATA_SPEC.md §D2).
camera:
  focal: 105.0
  cx: 47.5
  cy: 26.5
  baseline: 1.0
# HDF5 codec of pc1/flow: none, lzf, gzip or gzip1..9, optionally +shuffle. The main process
# compresses, so this bounds pairs/s: none is fastest (24 bytes per point, as the reference's
# .npy clouds); lzf+shuffle saves ~35 % for ~2.6x the CPU (see `egoflow bench prep_flyingthings`).
compression: none
