# The street ablation (docs/evidence/street_ablation.md): Table 4 at small scale. Shared by every row: tiny
# model, 512 points (2048 at validation), batch 4, 1200 steps, lr 1e-3 (the paper's 1e-4 learns little in a few
# hundred steps), seed 0, validated at the end only (`egoflow test` scores the run). A row gives its mode and variant.
train: {lr: 0.001, max_steps: 1200, epochs: 1000, batch_size: 4, seed: 0, val_every_epochs: 1000}
data: {num_points: 512, eval_num_points: 2048, stride: 1, num_workers: 0}
model: {preset: tiny}
