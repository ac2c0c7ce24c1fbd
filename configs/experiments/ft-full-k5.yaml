# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "full", variant decomposed, K = 5.
# Shared by every ft-*.yaml: tiny model, 512 points for training AND testing, batch 4, 300 steps (3 epochs), lr 1.0e-3
# (at the paper's 1e-4 these models learn little in a few hundred steps: the ft-*-k5-lr1e-4 rows), seed 0; scripts/ablation_ft.sh runs them all.
train:
  mode: full
  lr: 1.0e-3
  max_steps: 300
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 1000    # validate at the end only (`egoflow test` scores the run)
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
