# The CPU recipe (docs/evidence/cpu_recipe.md): mode "hybrid", decomposed K = 5, on one CPU core within 2 hours.
# Chosen from 15-22 minute pilots on the FlyingThings3D-like study set (scripts/study.py cpu_recipe OUT --pilots): the tiny
# preset learned faster per minute than small (held-out EPE3D 0.475 against 0.641 m after 400 steps); no pose
# dropout (the learning check's setting); HPLFlowNet's augmentation (without: 0.481 against 0.407 m at step 600); the
# refinement trained as in the authors' code (the converging setting trailed: 0.683 against 0.475 m at step 400);
# lr 1e-3 (the paper's 1e-4 learns little in a few thousand steps) halved at epochs 20, 26 and 32; batch 4;
# 512 points per cloud.
extends: studies/cpu_recipe/base
train:
  mode: hybrid
  lr_decay: {start_epoch: 20, every_epochs: 6, factor: 0.5}
  max_steps: 3600
  val_every_epochs: 4
model:
  variant: decomposed
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0}
