# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): cpu-pilot-tiny with the converging refinement setting (every
# step's pose supervised, later steps weighted more, no gradient between steps, K_t drawn from 1..8 per batch).
train:
  mode: hybrid
  lr: 1.0e-3
  epochs: 1000
  batch_size: 4
  seed: 0
  val_every_epochs: 2
  refine:
    supervise: every_step
    step_weights: increasing
    gamma: 0.8
    detach_between_steps: true
    random_iters: [1, 8]
data:
  num_points: 512
  eval_num_points: 512
  stride: 1
  num_workers: 0
model:
  preset: tiny
  variant: decomposed
  iters_train: 5
  iters_eval: 5
  pose: {dropout: 0.0}
