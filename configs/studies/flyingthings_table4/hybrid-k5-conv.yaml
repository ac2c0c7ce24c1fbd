# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md): mode "hybrid", variant decomposed, K = 5,
# the refinement trained in the converging setting. Otherwise hybrid-k5.yaml (base.yaml's settings).
extends: studies/flyingthings_table4/hybrid-k5
train:
  refine:                   # the converging setting: every partial product supervised,
    supervise: every_step   # later steps weighted more, the moved cloud a constant between steps,
    step_weights: increasing
    gamma: 0.8
    detach_between_steps: true
    random_iters: [1, 8]    # K_t drawn per batch, so the step map cannot count steps
