# The first-moments hybrid K = 5 row (hybrid-k5-moments.yaml) with a wider pose lattice: 16 channels per
# pose lattice layer (tiny: 8) and 128 fully connected units (tiny: 32); the flow network keeps tiny's widths.
# A learning-check pilot against the translation floor of the tiny pose regressor, docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments
model:
  pose:
    point_mlp: [8, 16]
    scales:
      - {factor: 3.0, down: [16]}
      - {factor: 2.0, down: [16]}
      - {factor: 1.0, down: [16], corr: {patch: [8], out: [16]}}
    fc: [128]
