# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): pilot-tiny with the converging refinement setting (every
# step's pose supervised, later steps weighted more, no gradient between steps, K_t drawn from 1..8 per batch).
extends: studies/cpu_recipe/pilot-tiny
train:
  refine:
    supervise: every_step
    step_weights: increasing
    gamma: 0.8
    detach_between_steps: true
    random_iters: [1, 8]
