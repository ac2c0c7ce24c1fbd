# The paper's model (Tishchenko et al. 2020, §3.1) with HPLFlowNet (Gu et al. 2019) as the
# non-rigid network, at the published widths. HPLFlowNet alone: 19,303,843 parameters.
name: paper
variant: decomposed          # total = HPLFlowNet alone (the paper's "total flow" ablation)
iters_train: 5               # pose refinement steps K while training ...
iters_eval: 5                # ... and at inference (the weights are shared, so they may differ)
lattice_mode: exact          # coarse scales from integer keys (device-independent); "reference" = float re-projection

flow:
  point_mlp: [32, 32, 64]
  # One row per lattice scale, finest first: scale factor, DownBCL widths, UpBCL widths, CorrBCL widths.
  scales:
    - {factor: 3.0,    down: [64, 64], up: [1024, 1024]}
    - {factor: 2.0,    down: [64, 64], up: [512, 512]}
    - {factor: 1.0,    down: [64, 64], up: [256, 256], corr: {patch: [32, 32], out: [64, 64]}}
    - {factor: 0.5,    down: [64, 64], up: [256, 256], corr: {patch: [32, 32], out: [64, 64]}}
    - {factor: 0.25,   down: [64, 64], up: [128, 128], corr: {patch: [32, 32], out: [64, 64]}}
    - {factor: 0.125,  down: [64, 64], up: [128, 128], corr: {patch: [32, 32], out: [64, 64]}}
    - {factor: 0.0625, down: [64, 64], up: [128, 128], corr: {patch: [32, 32], out: [64, 64]}}
  head: [1024, 512]          # per-point layers after the last UpBCL; a final layer gives the 3 flow components

pose:
  point_mlp: [32, 32, 64]
  scales:                    # the first scales of flow.scales; the correlation sits at the last one
    - {factor: 3.0, down: [64, 64]}
    - {factor: 2.0, down: [64, 64]}
    - {factor: 1.0, down: [64, 64], corr: {patch: [32, 32], out: [64, 64]}}
  fc: [2048, 2048]           # on the 192-value pooled descriptor; ReLU + dropout after each
  dropout: 0.5
