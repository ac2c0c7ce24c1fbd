# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): cpu-pilot-tiny without augmentation (a deliberate difference: the
# published protocol augments), to see whether augmentation is what keeps the ego-motion from being learned.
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
  augment: null
model:
  preset: tiny
  variant: decomposed
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0}
