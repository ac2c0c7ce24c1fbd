# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "full", variant decomposed, K = 1.
# Otherwise ft-hybrid-k1.yaml (the ft-*.yaml settings).
extends: ft-hybrid-k1
train:
  mode: full
