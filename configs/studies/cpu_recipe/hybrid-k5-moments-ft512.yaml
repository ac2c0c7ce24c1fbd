# The control of hybrid-k5-moments-ft8192.yaml: the same second stage (from hybrid-k5-moments's last
# checkpoint, lr 1.25e-4 constant, at most 60 minutes) at the first stage's 512 points per cloud, validated at the
# published 8192 points every 4 epochs. Its step 1200 is near the 8192-point stage's 1038 steps, its end at that stage's
# time: whether the denser clouds or the extra steps make the difference. docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments-ft8192
train:
  max_steps: 4000
  val_every_epochs: 4
data:
  num_points: 512
