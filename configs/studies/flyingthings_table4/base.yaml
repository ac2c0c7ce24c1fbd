# Table 4 on FlyingThings3D-like scenes (docs/evidence/flyingthings_table4.md). Shared by every row: tiny model,
# decomposed K = 5, 512 points for training AND testing, batch 4, 300 steps (3 epochs), lr 1e-3, seed 0, validated
# at the end only (`egoflow test` scores the run). A row gives its mode and what else it changes.
train: {lr: 0.001, max_steps: 300, epochs: 1000, batch_size: 4, seed: 0, val_every_epochs: 1000}
data: {num_points: 512, eval_num_points: 512, stride: 1, num_workers: 0}
model: {preset: tiny, variant: decomposed, iters_train: 5, iters_eval: 5}
