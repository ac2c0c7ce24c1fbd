# A tiny model for tests and the demo: the paper's structure (7 scales, correlations from the
# third scale, 3-scale pose network) with a few channels per layer, so it runs in seconds on a CPU.
name: tiny
variant: decomposed
iters_train: 2
iters_eval: 2
lattice_mode: exact
lattice: paper               # the scale factors of configs/lattice/paper.yaml, one per row of flow.scales

flow:
  point_mlp: [4, 8]
  scales:
    - {down: [8], up: [16, 16]}
    - {down: [8], up: [8, 8]}
    - {down: [8], up: [8], corr: {patch: [4], out: [8]}}
    - {down: [8], up: [8], corr: {patch: [4], out: [8]}}
    - {down: [8], up: [8], corr: {patch: [4], out: [8]}}
    - {down: [8], up: [8], corr: {patch: [4], out: [8]}}
    - {down: [8], up: [8], corr: {patch: [4], out: [8]}}
  head: [16]

pose:
  point_mlp: [4, 8]
  scales:
    - {down: [8]}
    - {down: [8]}
    - {down: [8], corr: {patch: [4], out: [8]}}
  fc: [32]
  dropout: 0.5
