# A second stage for the first-moments hybrid K = 5 row: its 3600 steps at 512 points
# (hybrid-k5-moments.yaml, 60 minutes on one core), then this config, initialised from its last checkpoint
# (scripts/study.py passes --init), at the published 8192 points per cloud for at most 60 minutes, so the two
# stages fit the 2-hour budget. The rate is the one the first stage ends at (1e-3 halved three times), kept
# constant; validation at 8192 points every 2 epochs. A tiny step at 4 x 8192 points costs ~4.5x one at 4 x 512,
# so the stage holds ~1000 steps. docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/base
train:
  mode: hybrid
  lr: 0.000125
  lr_decay: {factor: 1.0}
  max_steps: 1200
  val_every_epochs: 2
data: {num_points: 8192, eval_num_points: 8192}
model:
  variant: decomposed
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0, pooling: moments}
