# The first-moments hybrid K = 5 row (hybrid-k5-moments.yaml) with a wider fully connected pose layer,
# 128 units against tiny's 32 (the lattice layers keep tiny's 8 channels). The learning check on the study
# set's first 8 training pairs fits the translation faster with it (RLE 0.34 against 0.38 of zero motion,
# 300 steps); docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments
model:
  pose: {fc: [128]}
