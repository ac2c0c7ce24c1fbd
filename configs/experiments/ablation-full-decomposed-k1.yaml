# Table 4 at small scale: mode "full", variant decomposed-k1. Shared settings in every ablation-*.yaml:
# tiny model, 512 points, batch 4, 1200 steps, lr 1e-3 (the paper's 1e-4 learns little in a few hundred steps), seed 0.
train:
  mode: full
  lr: 1.0e-3
  max_steps: 1200
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 1000    # validate at the end only (`egoflow test` scores the run)
data:
  num_points: 512
  eval_num_points: 2048
  stride: 1
  num_workers: 0
model:
  preset: tiny
  variant: decomposed
  iters_train: 1
  iters_eval: 1
