# The control of cpu-hybrid-k5-moments-ft8192.yaml: the same second stage (from cpu-hybrid-k5-moments's last
# checkpoint, lr 1.25e-4 constant, at most 60 minutes) at the first stage's 512 points per cloud, validated at the
# published 8192 points every 4 epochs. Its step 1200 is near the 8192-point stage's 1038 steps, its end at that stage's
# time: whether the denser clouds or the extra steps make the difference. docs/evidence/cpu_recipe.md.
train:
  mode: hybrid
  lr: 1.25e-4
  lr_decay: {factor: 1.0}     # constant
  max_steps: 4000
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 4
data:
  num_points: 512
  eval_num_points: 8192
  stride: 1
  num_workers: 0
model:
  preset: tiny
  variant: decomposed
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0, pooling: moments}
