# Table 4 at small scale: mode "full", variant total. Shared settings in base.yaml:
# tiny model, 512 points, batch 4, 1200 steps, lr 1e-3 (the paper's 1e-4 learns little in a few hundred steps), seed 0.
extends: studies/street_ablation/base
train: {mode: full}
model: {variant: total, iters_train: 1, iters_eval: 1}
