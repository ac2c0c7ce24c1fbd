# The CPU recipe's study (docs/evidence/cpu_recipe.md). Shared by every row: tiny model, 512 points for training
# and validation, batch 4, lr 1e-3, seed 0. A row gives its mode, variant, schedule and what else it changes;
# the pilots extend pilot-tiny.
train: {lr: 0.001, epochs: 1000, batch_size: 4, seed: 0}
data: {num_points: 512, eval_num_points: 512, stride: 1, num_workers: 0}
model: {preset: tiny}
