# Table 4 at the CPU recipe (docs/evidence/cpu_recipe.md): mode "hybrid", decomposed K = 1; otherwise hybrid-k5.yaml.
extends: studies/cpu_recipe/hybrid-k5
model:
  iters_train: 1
  iters_eval: 1
