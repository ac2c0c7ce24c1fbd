# The learning-rate check: hybrid-k5 at the paper's lr 1e-4, everything else equal.
extends: studies/flyingthings_table4/hybrid-k5
train:
  lr: 1.0e-4                # the paper's; ft-hybrid-k5 uses 1e-3
