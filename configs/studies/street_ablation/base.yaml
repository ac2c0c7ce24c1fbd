train: {lr: 0.001, max_steps: 1200, epochs: 1000, batch_size: 4, seed: 0, val_every_epochs: 1000}
data: {num_points: 512, eval_num_points: 2048, stride: 1, num_workers: 0}
model: {preset: tiny}
