# The 8192-point second stage (cpu-hybrid-k5-moments-ft8192.yaml) with the rigid loss weighted 3 instead of
# the paper's 1 (an explicit option: train.loss_weights): the 8192-point stage's validation RLE stays at
# ~0.186 m from its step 200 on while every other term improves, so this tests whether more weight on the
# supervised pose moves the translation. Same start (--init from cpu-hybrid-k5-moments' last checkpoint,
# passed by scripts/cpu_recipe.sh), rate, budget and validation. docs/evidence/cpu_recipe.md.
train:
  mode: hybrid
  loss_weights: {rigid: 3.0}
  lr: 1.25e-4
  lr_decay: {factor: 1.0}     # constant
  max_steps: 1200
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 2
data:
  num_points: 8192
  eval_num_points: 8192
  stride: 1
  num_workers: 0
model:
  preset: tiny
  variant: decomposed
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0, pooling: moments}
