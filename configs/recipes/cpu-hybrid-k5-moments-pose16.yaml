# The shipped model's first stage (pretrained:ft-hybrid-tiny, docs/evidence/cpu_recipe.md): hybrid, decomposed
# K = 5, the pose descriptor pooled with first moments, 16 channels per pose lattice layer and 128 fully
# connected pose units, the flow network at tiny's widths; 3600 steps at 512 points per cloud on one CPU core,
# lr 1e-3 halved at epochs 20, 26 and 32. The whole of the study row studies/cpu_recipe/hybrid-k5-moments-pose16,
# written out so that an installed egoflow has it (tests/test_studies.py keeps the two equal).
train:
  batch_size: 4
  epochs: 1000
  lr: 0.001
  lr_decay: {every_epochs: 6, factor: 0.5, start_epoch: 20}
  max_steps: 3600
  mode: hybrid
  seed: 0
  val_every_epochs: 4
data: {eval_num_points: 512, num_points: 512, num_workers: 0, stride: 1}
model:
  iters_eval: 5
  iters_train: 5
  pose:
    dropout: 0.0
    fc: [128]
    point_mlp: [8, 16]
    pooling: moments
    scales:
    - down: [16]
      factor: 3.0
    - down: [16]
      factor: 2.0
    - corr:
        out: [16]
        patch: [8]
      down: [16]
      factor: 1.0
  preset: tiny
  variant: decomposed
