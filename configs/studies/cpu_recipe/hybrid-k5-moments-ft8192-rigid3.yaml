# The 8192-point second stage (hybrid-k5-moments-ft8192.yaml) with the rigid loss weighted 3 instead of
# the paper's 1 (an explicit option: train.loss_weights): the 8192-point stage's validation RLE stays at
# ~0.186 m from its step 200 on while every other term improves, so this tests whether more weight on the
# supervised pose moves the translation. Same start (--init from hybrid-k5-moments' last checkpoint,
# passed by scripts/study.py), rate, budget and validation. docs/evidence/cpu_recipe.md.
extends: studies/cpu_recipe/hybrid-k5-moments-ft8192
train:
  loss_weights: {rigid: 3.0}
