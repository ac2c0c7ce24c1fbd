# The CPU recipe (docs/evidence/cpu_recipe.md) in mode "self": hybrid-k5.yaml, self-supervised.
extends: studies/cpu_recipe/hybrid-k5
train:
  mode: self
