# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "hybrid", variant decomposed, K = 1.
# Otherwise hybrid-k5.yaml (base.yaml's settings).
extends: studies/flyingthings_table4/hybrid-k5
model:
  iters_train: 1
  iters_eval: 1
