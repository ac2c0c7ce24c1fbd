# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): the tiny preset without pose dropout, hybrid K = 5, lr 1e-3 constant,
# validated every 2 epochs; scripts/study.py cpu_recipe OUT --pilots runs it for 22 minutes of wall time beside another pilot.
extends: studies/cpu_recipe/base
train: {mode: hybrid, val_every_epochs: 2}
model:
  variant: decomposed
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0}
