# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "self", variant decomposed, K = 5.
# Otherwise hybrid-k5.yaml (base.yaml's settings).
extends: studies/flyingthings_table4/hybrid-k5
train:
  mode: self
