# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): pilot-tiny with the pose regressor's descriptor pooled
# with first moments over the vertex positions (pose.pooling: moments, an option: the paper pools the mean),
# so that it can tell roll and sideways translation from the rest; hybrid K = 5, lr 1e-3 constant, validated
# every 2 epochs.
extends: studies/cpu_recipe/pilot-tiny
model:
  pose: {pooling: moments}
