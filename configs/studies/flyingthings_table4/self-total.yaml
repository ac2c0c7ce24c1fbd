# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "self", variant total, K = 1.
# Otherwise hybrid-total.yaml (base.yaml's settings).
extends: studies/flyingthings_table4/hybrid-total
train:
  mode: self
