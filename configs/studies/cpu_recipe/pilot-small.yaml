# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): the small preset without pose dropout, hybrid K = 5, lr 1e-3 constant,
# validated every 2 epochs; scripts/study.py cpu_recipe OUT --pilots runs it for 22 minutes of wall time beside another pilot.
extends: studies/cpu_recipe/pilot-tiny
model: {preset: small}
