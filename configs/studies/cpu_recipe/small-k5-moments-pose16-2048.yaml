# The shipped model's configuration (hybrid-k5-moments-pose16: first-moments pose descriptor, 16-channel pose
# lattice, 128 pose units) with the flow network at small's widths (twice tiny's) and trained at 2048 points per
# cloud throughout: a candidate for a stronger residual flow on real pairs, where the dynamic points limit the
# shipped model (docs/evidence/real_data.md). The same 3600 steps and schedule as the recipe.
# docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments-pose16
data:
  num_points: 2048
  eval_num_points: 2048
model:
  preset: small
