# A CPU-recipe pilot (docs/evidence/cpu_recipe.md): pilot-tiny with a wider pose regressor (32 channels per
# lattice layer, 256 -> 256 fully connected, against tiny's 8 and 32), the flow network
# at tiny widths; hybrid K = 5, lr 1e-3 constant, validated every 2 epochs.
extends: studies/cpu_recipe/pilot-tiny
model:
  pose:
    point_mlp: [16, 32]
    scales:
    - factor: 3.0
      down: [32]
    - factor: 2.0
      down: [32]
    - factor: 1.0
      down: [32]
      corr:
        patch: [16]
        out: [32]
    fc: [256, 256]
