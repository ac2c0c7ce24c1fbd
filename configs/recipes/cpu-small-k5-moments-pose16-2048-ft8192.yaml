# The shipped pretrained:ft-hybrid-small's second stage: the first stage (cpu-small-k5-moments-pose16-2048)
# trained on at the published 8192 points per cloud, initialised from its last checkpoint (--init), for at most
# 60 minutes at the rate the first stage ends at, kept constant. The whole of the study row
# studies/cpu_recipe/small-k5-moments-pose16-2048-ft8192 (tests/test_studies.py keeps the two equal).
train:
  batch_size: 4
  epochs: 1000
  lr: 0.000125
  lr_decay: {factor: 1.0}
  max_steps: 1200
  mode: hybrid
  seed: 0
  val_every_epochs: 2
data: {eval_num_points: 8192, num_points: 8192, num_workers: 0, stride: 1}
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
  preset: small
  variant: decomposed
