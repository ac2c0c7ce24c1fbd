# The 8192-point second stage (hybrid-k5-moments-ft8192.yaml) of the row with the wider fully connected
# pose layer (hybrid-k5-moments-fc128.yaml), initialised from that row's last checkpoint
# (scripts/study.py passes --init); same rate, budget and validation. docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments-ft8192
model:
  pose: {fc: [128]}
