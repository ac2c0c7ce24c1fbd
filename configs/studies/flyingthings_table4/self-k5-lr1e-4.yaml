# The learning-rate check: self-k5 at the paper's lr 1e-4, everything else equal.
# Otherwise hybrid-k5-lr1e-4.yaml (base.yaml's settings).
extends: studies/flyingthings_table4/hybrid-k5-lr1e-4
train:
  mode: self
