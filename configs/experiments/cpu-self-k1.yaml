# Table 4 at the CPU recipe (docs/evidence/cpu_recipe.md): mode "self", decomposed K = 1; otherwise cpu-self-k5.yaml.
train:
  mode: self
  lr: 1.0e-3
  lr_decay: {start_epoch: 20, every_epochs: 6, factor: 0.5}
  max_steps: 3600         # 36 epochs of the 400-pair study set at batch 4
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 4
data:
  num_points: 512
  eval_num_points: 512
  stride: 1
  num_workers: 0
model:
  preset: tiny
  variant: decomposed
  iters_train: 1
  iters_eval: 1
  pose: {dropout: 0.0}
