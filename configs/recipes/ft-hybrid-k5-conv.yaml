# The recipe `egoflow demo` trains from scratch where no shipped model is installed: hybrid, decomposed K = 5,
# tiny model, 512 points, batch 4, lr 1e-3, the refinement trained in the converging setting. The whole of the
# study row studies/flyingthings_table4/hybrid-k5-conv (tests/test_studies.py keeps the two equal).
train:
  batch_size: 4
  epochs: 1000
  lr: 0.001
  max_steps: 300
  mode: hybrid
  refine:
    detach_between_steps: true
    gamma: 0.8
    random_iters: [1, 8]
    step_weights: increasing
    supervise: every_step
  seed: 0
  val_every_epochs: 1000
data: {eval_num_points: 512, num_points: 512, num_workers: 0, stride: 1}
model: {iters_eval: 5, iters_train: 5, preset: tiny, variant: decomposed}
