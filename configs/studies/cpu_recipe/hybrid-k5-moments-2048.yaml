# The first-moments hybrid K = 5 row (hybrid-k5-moments.yaml) trained at 2048 points per cloud instead of
# 512: the same 3600 steps and schedule. At 512 points the row scores better at its training count than at the
# published 8192 (seed 0: 0.220 against 0.234 m; 7000 steps: 0.206 against 0.256), so the model may be fitting
# the density it is trained at. A tiny step at 4 x 2048 points costs ~1.7x one at 4 x 512 (1.2 against 0.72 s of
# CPU time), so the 3600 steps still fit the 2-hour budget. docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments
data:
  num_points: 2048
  eval_num_points: 2048
