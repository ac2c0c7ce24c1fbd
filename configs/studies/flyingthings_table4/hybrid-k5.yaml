# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "hybrid", variant decomposed, K = 5.
# Shared by base.yaml: tiny model, 512 points for training AND testing, batch 4, 300 steps (3 epochs), lr 1.0e-3
# (at the paper's 1e-4 these models learn little in a few hundred steps: the *-k5-lr1e-4 rows), seed 0; scripts/study.py flyingthings_table4 runs them all.
extends: studies/flyingthings_table4/base
train: {mode: hybrid}
