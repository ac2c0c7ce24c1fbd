# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "hybrid", variant decomposed, K = 1.
# Otherwise ft-hybrid-k5.yaml (the ft-*.yaml settings).
extends: ft-hybrid-k5
model:
  iters_train: 1
  iters_eval: 1
