# The pose-initialisation comparison: hybrid-k5 with every pose-network layer Xavier-normal.
extends: studies/flyingthings_table4/hybrid-k5
train:
  pose_init: xavier        # the authors' initialisation; ft-hybrid-k5 keeps the default zero
