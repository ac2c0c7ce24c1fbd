# The accuracy price of bf16-mixed (docs/evidence/cpu_recipe.md, "bf16-mixed at the recipe's first 900 steps"):
# the first 900 steps of the tiny recipe row (hybrid-k5-moments-pose16.yaml: lr 1e-3, still constant there),
# validated at the published 8192 points every 200 steps; trained once in float32 and once with
# --precision bf16-mixed, same seed and data.
extends: studies/cpu_recipe/hybrid-k5-moments-pose16
train:
  max_steps: 900
  val_every_epochs: 2
data: {eval_num_points: 8192}
