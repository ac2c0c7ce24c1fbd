# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): cpu-pilot-tiny with the pose regressor's descriptor pooled
# with first moments over the vertex positions (pose.pooling: moments, an option: the paper pools the mean),
# so that it can tell roll and sideways translation from the rest; hybrid K = 5, lr 1e-3 constant, validated
# every 2 epochs.
train:
  mode: hybrid
  lr: 1.0e-3
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 2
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
