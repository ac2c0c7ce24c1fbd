# The learning-rate check: ft-self-k5 at the paper's lr 1e-4, everything else equal.
# Otherwise ft-hybrid-k5-lr1e-4.yaml (the ft-*.yaml settings).
extends: ft-hybrid-k5-lr1e-4
train:
  mode: self
