# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "self", variant total, K = 1.
# Otherwise ft-hybrid-total.yaml (the ft-*.yaml settings).
extends: ft-hybrid-total
train:
  mode: self
