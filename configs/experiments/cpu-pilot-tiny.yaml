# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): the tiny preset without pose dropout, hybrid K = 5, lr 1e-3 constant,
# validated every 2 epochs; scripts/cpu_recipe.sh --pilots runs it for 22 minutes of wall time beside another pilot.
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
  pose: {dropout: 0.0}
