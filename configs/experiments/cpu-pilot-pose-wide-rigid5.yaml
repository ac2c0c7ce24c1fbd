# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): cpu-pilot-pose-wide with the rigid loss weighted 5 (hybrid: 1):
# the pose regressor at 32 channels per lattice layer and 256 -> 256 fully connected, the flow network at tiny
# widths; hybrid K = 5, lr 1e-3 constant, validated every 2 epochs.
train:
  mode: hybrid
  lr: 1.0e-3
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 2
  loss_weights: {rigid: 5.0}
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
  pose:
    point_mlp: [16, 32]
    scales:
      - {factor: 3.0, down: [32]}
      - {factor: 2.0, down: [32]}
      - {factor: 1.0, down: [32], corr: {patch: [16], out: [32]}}
    fc: [256, 256]
    dropout: 0.0
