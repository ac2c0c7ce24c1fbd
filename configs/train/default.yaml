# The training defaults, for reading: the paper's (§4 "Implementation details", appendix A) and
# HPLFlowNet's data protocol. The defaults themselves are the typed schema in egoflow/training/config.py;
# `egoflow fit` does not read this file, and tests/test_config.py keeps it equal to the schema.
# `egoflow fit` merges, in order: these defaults, the --config experiment (a name in configs/recipes or
# configs/studies, or a YAML path), then the command-line options; nested mappings merge key by key. An unknown key is an
# error. The resolved result is written to RUN_DIR/config.yaml and stored in every checkpoint.
train:
  mode: hybrid            # full | hybrid | self: loss weights from the table in docs/DESIGN.md
  loss_weights: {}        # per-term overrides, e.g. {forward_backward: 0.5}; rotation = w_rot (10)
  lr: 1.0e-4              # Adam
  lr_decay:               # constant for 85 epochs, then x0.7 every 35 epochs
    start_epoch: 85
    every_epochs: 35
    factor: 0.7
  epochs: 85
  max_steps: -1           # > 0 stops after that many optimiser steps instead
  batch_size: 1           # the paper trained at batch size 1
  seed: 0
  precision: 32-true      # Lightning's names: 32-true, 16-mixed, bf16-mixed, ...
  gradient_clip: null     # e.g. 10.0 to clip the gradient norm
  divergence_factor: 10.0 # stop when the running mean of the loss exceeds this multiple of its lowest; null: never
  pose_init: zero         # zero: the pose regressor's last layer starts at zero (every step at ΔT = I); xavier
  refine:                 # how the K pose-refinement steps are trained
    supervise: final      # final: the rigid loss on the last step's pose; every_step: on every step's
    step_weights: uniform # every_step: uniform, or increasing (step i of K weighs gamma**(K-i))
    gamma: 0.8            # in (0, 1]
    detach_between_steps: false   # true: no gradient flows from one step's pose into the next step
    lattice_gradient: false       # true: the lattice of the moved cloud keeps the graph of its positions
    random_iters: null    # [lo, hi]: draw K per training step from lo..hi (1 <= lo <= hi); null: iters_train
  val_every_epochs: 1
  log_every_steps: 10
  init: null            # the checkpoint the weights start from (a file or pretrained:NAME; fit --init)
  init_sha256: null     # its SHA-256: fit records both, and refuses a file whose digest is not this

data:
  num_points: 8192        # drawn independently from pc1 and pc2 (with replacement when a pair has fewer)
  # The published evaluation: 8192 points per cloud, pc1 and pc2 sampled independently after the 35 m
  # depth cut. null = every point of a pair (evaluated at batch size 1).
  eval_num_points: 8192
  eval_seed: 0            # seed of the evaluation sampling
  max_depth: 35.0
  stride: 4               # the paper trained on every 4th pair
  num_workers: 2
  augment:                # HPLFlowNet's augmentation (null: none); scaling is skipped for decomposed models
    rotation_deg: 10.0
    shift: 1.0
    scale_low: 0.95
    scale_high: 1.05
    pc2_shift: 0.3
    jitter_sigma: 0.01    # jitter = clip(sigma*randn, -clip, clip): clip 0 (published) adds no jitter
    jitter_clip: 0.0

model: paper              # a preset of configs/model (paper, w8, tiny), a YAML path, {preset: NAME, <overrides>}
                          # or a full width table
