# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "full", variant decomposed, K = 1.
# Otherwise hybrid-k1.yaml (base.yaml's settings).
extends: studies/flyingthings_table4/hybrid-k1
train:
  mode: full
