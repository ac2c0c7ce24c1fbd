# The first-moments hybrid K = 5 row (cpu-hybrid-k5-moments.yaml) at a longer budget within the same 2 hours:
# 7000 steps (70 epochs of the 400-pair study set) with the lr halvings at the same fractions of the run
# (epochs 39, 50 and 61, as 20, 26 and 32 of 36). At 3600 steps its held-out EPE3D was still falling
# (0.230 -> 0.220 m over the last 800 steps), and this row's step now runs at ~65 steps a minute on one
# core beside another run, so 2 hours hold ~7000 steps. docs/evidence/cpu_recipe.md.
train:
  mode: hybrid
  lr: 1.0e-3
  lr_decay: {start_epoch: 39, every_epochs: 11, factor: 0.5}
  max_steps: 7000
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 7
data:
  num_points: 512
  eval_num_points: 512
  stride: 1
  num_workers: 0
model:
  preset: tiny
  variant: decomposed
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0, pooling: moments}
