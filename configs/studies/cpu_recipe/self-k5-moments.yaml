# The CPU recipe's self K = 5 row (self-k5.yaml) with the pose descriptor pooled with first moments
# (pose.pooling: moments, an option; the paper pools the mean), docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments
train:
  mode: self
