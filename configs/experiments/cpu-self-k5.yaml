# The CPU recipe (docs/evidence/cpu_recipe.md) in mode "self": cpu-hybrid-k5.yaml, self-supervised.
extends: cpu-hybrid-k5
train:
  mode: self
