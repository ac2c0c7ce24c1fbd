train: {lr: 0.001, epochs: 1000, batch_size: 4, seed: 0}
data: {num_points: 512, eval_num_points: 512, stride: 1, num_workers: 0}
model: {preset: tiny}
