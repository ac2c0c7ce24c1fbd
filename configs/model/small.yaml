# Between tiny and w8: tiny's structure with twice its widths, and a pose regressor that
# can hold a 6-DoF motion (two 128-wide layers on the pooled descriptor instead of one of 32). For CPU
# studies where tiny's flat training loss says it cannot learn the ego-motion in the budget.
name: small
variant: decomposed
iters_train: 2
iters_eval: 2
lattice_mode: exact
lattice: paper               # the scale factors of configs/lattice/paper.yaml, one per row of flow.scales

flow:
  point_mlp: [8, 16]
  scales:
    - {down: [16], up: [32, 32]}
    - {down: [16], up: [16, 16]}
    - {down: [16], up: [16], corr: {patch: [8], out: [16]}}
    - {down: [16], up: [16], corr: {patch: [8], out: [16]}}
    - {down: [16], up: [16], corr: {patch: [8], out: [16]}}
    - {down: [16], up: [16], corr: {patch: [8], out: [16]}}
    - {down: [16], up: [16], corr: {patch: [8], out: [16]}}
  head: [32]

pose:
  point_mlp: [8, 16]
  scales:
    - {down: [16]}
    - {down: [16]}
    - {down: [16], corr: {patch: [8], out: [16]}}
  fc: [128, 128]
  dropout: 0.5
