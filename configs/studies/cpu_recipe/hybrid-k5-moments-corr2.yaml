# The first-moments hybrid K = 5 row (hybrid-k5-moments.yaml) with a two-scale pose network whose
# correlation sits at the second scale (factor 2, finer than the paper's third): a learning-check pilot only
# (docs/evidence/cpu_recipe.md), it fitted the translation of 8 study pairs more slowly (RLE 0.46 against
# 0.38 of zero motion, 300 steps).
extends: studies/cpu_recipe/hybrid-k5-moments
model:
  pose:
    scales:
      - {factor: 3.0, down: [8]}
      - {factor: 2.0, down: [8], corr: {patch: [4], out: [8]}}
