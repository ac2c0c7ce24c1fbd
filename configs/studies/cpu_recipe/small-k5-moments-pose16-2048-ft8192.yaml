# The 8192-point second stage (hybrid-k5-moments-ft8192.yaml: lr 1.25e-4 constant, validated at 8192 points
# every 200 steps, 60 minutes) of the small-width row trained at 2048 points (small-k5-moments-pose16-2048.yaml),
# initialised from that row's last checkpoint (scripts/study.py passes --init). docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments-pose16-ft8192
model:
  preset: small
