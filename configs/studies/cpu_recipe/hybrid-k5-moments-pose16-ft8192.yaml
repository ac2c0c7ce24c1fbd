# The 8192-point second stage (hybrid-k5-moments-ft8192.yaml) of the row with the wider pose lattice
# (hybrid-k5-moments-pose16.yaml: 16 channels per pose lattice layer, 128 fully connected units),
# initialised from that row's last checkpoint (scripts/study.py passes --init); same rate, budget and
# validation. docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments-ft8192
model:
  pose:
    point_mlp: [8, 16]
    scales:
      - {factor: 3.0, down: [16]}
      - {factor: 2.0, down: [16]}
      - {factor: 1.0, down: [16], corr: {patch: [8], out: [16]}}
    fc: [128]
