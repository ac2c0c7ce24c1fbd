# Table 4 at the CPU recipe (docs/evidence/cpu_recipe.md): mode "self", decomposed K = 1; otherwise self-k5.yaml.
extends: studies/cpu_recipe/hybrid-k5
train:
  mode: self
model:
  iters_train: 1
  iters_eval: 1
