# The first-moments hybrid K = 5 row (hybrid-k5-moments.yaml) at a longer budget within the same 2 hours:
# 7000 steps (70 epochs of the 400-pair study set) with the lr halvings at the same fractions of the run
# (epochs 39, 50 and 61, as 20, 26 and 32 of 36). At 3600 steps its held-out EPE3D was still falling
# (0.230 -> 0.220 m over the last 800 steps), and this row's step now runs at ~65 steps a minute on one
# core beside another run, so 2 hours hold ~7000 steps. docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments
train:
  lr_decay: {start_epoch: 39, every_epochs: 11, factor: 0.5}
  max_steps: 7000
  val_every_epochs: 7
