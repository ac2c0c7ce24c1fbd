# A third stage of the street mix (pretrained:ft-kittilike-hybrid-small, docs/evidence/cpu_recipe.md, "A third
# stage at a quarter of the rate"): the second stage's recipe at lr 3.125e-5, constant, validated every 200 steps,
# from the shipped model (--init), on the same two training files. Measured and not shipped.
extends: studies/cpu_recipe/small-k5-moments-pose16-2048-ft8192
train:
  lr: 0.00003125
  max_steps: 4000
  val_every_epochs: 1
