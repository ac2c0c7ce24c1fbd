# The CPU recipe's self K = 5 row with the pose descriptor pooled with first moments (pose.pooling: moments,
# an option; the paper pools the mean), docs/evidence/cpu_recipe.md. The recipe, as cpu-self-k5.yaml:
# Chosen from 15-22 minute pilots on the FlyingThings3D-like study set (scripts/cpu_recipe.sh --pilots): the tiny
# preset learned faster per minute than small (held-out EPE3D 0.475 against 0.641 m after 400 steps); no pose
# dropout (the learning check's setting); HPLFlowNet's augmentation (without: 0.481 against 0.407 m at step 600); the
# refinement trained as in the authors' code (the converging setting trailed: 0.683 against 0.475 m at step 400);
# lr 1e-3 (the paper's 1e-4 learns little in a few thousand steps) halved at epochs 20, 26 and 32; batch 4;
# 512 points per cloud.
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
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0, pooling: moments}
