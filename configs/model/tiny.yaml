# A tiny model for tests and the demo: the paper's structure (7 scales, correlations from the
# third scale, 3-scale pose network) with a few channels per layer, so it runs in seconds on a CPU.
name: tiny
variant: decomposed
iters_train: 2
iters_eval: 2
lattice_mode: exact

flow:
  point_mlp: [4, 8]
  scales:
    - {factor: 3.0,    down: [8], up: [16, 16]}
    - {factor: 2.0,    down: [8], up: [8, 8]}
    - {factor: 1.0,    down: [8], up: [8], corr: {patch: [4], out: [8]}}
    - {factor: 0.5,    down: [8], up: [8], corr: {patch: [4], out: [8]}}
    - {factor: 0.25,   down: [8], up: [8], corr: {patch: [4], out: [8]}}
    - {factor: 0.125,  down: [8], up: [8], corr: {patch: [4], out: [8]}}
    - {factor: 0.0625, down: [8], up: [8], corr: {patch: [4], out: [8]}}
  head: [16]

pose:
  point_mlp: [4, 8]
  scales:
    - {factor: 3.0, down: [8]}
    - {factor: 2.0, down: [8]}
    - {factor: 1.0, down: [8], corr: {patch: [4], out: [8]}}
  fc: [32]
  dropout: 0.5
