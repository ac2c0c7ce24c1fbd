# The paper's model (Tishchenko et al. 2020, §3.1) with HPLFlowNet (Gu et al. 2019) as the
# non-rigid network, at the published widths. HPLFlowNet alone: 19,303,843 parameters.
name: paper
variant: decomposed          # total = HPLFlowNet alone (the paper's "total flow" ablation)
iters_train: 5               # pose refinement steps K while training ...
iters_eval: 5                # ... and at inference (the weights are shared, so they may differ)
lattice_mode: exact          # coarse scales from integer keys (device-independent); "reference" = float re-projection
lattice: paper               # the scale factors of configs/lattice/paper.yaml, one per row of flow.scales

flow:
  point_mlp: [32, 32, 64]
  # One row per lattice scale, finest first: DownBCL widths, UpBCL widths, CorrBCL widths.
  scales:
    - {down: [64, 64], up: [1024, 1024]}
    - {down: [64, 64], up: [512, 512]}
    - {down: [64, 64], up: [256, 256], corr: {patch: [32, 32], out: [64, 64]}}
    - {down: [64, 64], up: [256, 256], corr: {patch: [32, 32], out: [64, 64]}}
    - {down: [64, 64], up: [128, 128], corr: {patch: [32, 32], out: [64, 64]}}
    - {down: [64, 64], up: [128, 128], corr: {patch: [32, 32], out: [64, 64]}}
    - {down: [64, 64], up: [128, 128], corr: {patch: [32, 32], out: [64, 64]}}
  head: [1024, 512]          # per-point layers after the last UpBCL; a final layer gives the 3 flow components

pose:
  point_mlp: [32, 32, 64]
  scales:                    # the first scales of flow.scales (their factors); the correlation sits at the last one
    - {down: [64, 64]}
    - {down: [64, 64]}
    - {down: [64, 64], corr: {patch: [32, 32], out: [64, 64]}}
  fc: [2048, 2048]           # on the 192-value pooled descriptor; ReLU + dropout after each
  dropout: 0.5
