# Every channel width of paper.yaml divided by 8: the reduced models of the golden test vectors
# (tests/golden/README.md "Width reduction"). HPLFlowNet alone: 321,047 parameters.
name: w8
variant: decomposed
iters_train: 2
iters_eval: 2
lattice_mode: exact
lattice: paper               # the scale factors of configs/lattice/paper.yaml, one per row of flow.scales

flow:
  point_mlp: [4, 4, 8]
  scales:
    - {down: [8, 8], up: [128, 128]}
    - {down: [8, 8], up: [64, 64]}
    - {down: [8, 8], up: [32, 32], corr: {patch: [4, 4], out: [8, 8]}}
    - {down: [8, 8], up: [32, 32], corr: {patch: [4, 4], out: [8, 8]}}
    - {down: [8, 8], up: [16, 16], corr: {patch: [4, 4], out: [8, 8]}}
    - {down: [8, 8], up: [16, 16], corr: {patch: [4, 4], out: [8, 8]}}
    - {down: [8, 8], up: [16, 16], corr: {patch: [4, 4], out: [8, 8]}}
  head: [128, 64]

pose:
  point_mlp: [4, 4, 8]
  scales:
    - {down: [8, 8]}
    - {down: [8, 8]}
    - {down: [8, 8], corr: {patch: [4, 4], out: [8, 8]}}
  fc: [256, 256]
  dropout: 0.5
