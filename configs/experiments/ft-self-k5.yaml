# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "self", variant decomposed, K = 5.
# Otherwise ft-hybrid-k5.yaml (the ft-*.yaml settings).
extends: ft-hybrid-k5
train:
  mode: self
