# Training defaults of the paper (§4 "Implementation details", appendix A) and HPLFlowNet's data protocol.
# `egoflow fit` merges, in order: this file, the file given with --config, then command-line options.
# The resolved result is written to RUN_DIR/config.yaml and stored in every checkpoint.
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
  precision: 32-true
  gradient_clip: null     # e.g. 10.0 to clip the gradient norm
  zero_init_pose: true    # the pose regressor's last layer starts at zero, i.e. every step at ΔT = I
  val_every_epochs: 1
  log_every_steps: 10

data:
  num_points: 8192        # drawn independently from pc1 and pc2 (with replacement when a pair has fewer)
  eval_num_points: 8192   # null = every point of a pair (the published evaluation at batch size 1)
  max_depth: 35.0
  stride: 4               # the paper trained on every 4th pair
  num_workers: 2
  augment:                # HPLFlowNet's augmentation; scaling is skipped when a pose is supervised
    rotation_deg: 10.0
    shift: 1.0
    scale_low: 0.95
    scale_high: 1.05
    pc2_shift: 0.3
    jitter_sigma: 0.01
    jitter_clip: 0.0

model: paper              # a preset of configs/model (paper, w8, tiny) or a YAML path
