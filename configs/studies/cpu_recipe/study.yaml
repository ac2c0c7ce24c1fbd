# The plan of `scripts/study.py cpu_recipe` (docs/evidence/cpu_recipe.md): rows trained on the fixed
# FlyingThings3D-like study set (400 train / 100 held-out pairs, seed 11), each capped at 120 minutes of training
# time on one core and validated on the held-out pairs; scored at the published protocol (8192 points) and at the
# training count (512), with the K_i sweep 1/5/10/20/30; ICP and zero flow at both protocols. With no RUN named:
# hybrid-k5 and self-k5 side by side. The pilots the recipe was chosen from are trained for 22 minutes and not
# scored (their validation curves are the comparison).
out: runs/cpu
jobs: 2
minutes: 120
prepare:
  done: data/val.h5
  commands:
    - [prep, synthetic, "{out}/data", --scenes, flyingthings, --pairs, "500", --seed, "11", --val-fraction, "0.2"]
fit: [--data, "{out}/data/train.h5", --val, "{out}/data/val.h5", --accelerator, cpu, --devices, "1"]
evaluations:
  test-8192: {options: [--data, "{out}/data/val.h5"]}
  test: {options: [--data, "{out}/data/val.h5", --points, "512", --refinement-check]}
  iters:
    options: [--data, "{out}/data/val.h5", --points, "512", --iters, "1,5,10,20,30"]
    done: residual_vs_step.png
    unless: [total]   # total flow: no refinement steps
# ICP at the settings this study's page reports (5 cm voxels, 50 iterations), not the baseline's defaults
# (docs/guide/evaluation.md), so that a rerun gives the page's rows.
baselines:
  icp-8192: [--data, "{out}/data/val.h5", --icp-voxel, "0.05", --icp-iterations, "50"]
  icp: [--data, "{out}/data/val.h5", --points, "512", --icp-voxel, "0.05", --icp-iterations, "50"]
  zero-8192: [--data, "{out}/data/val.h5"]
  zero: [--data, "{out}/data/val.h5", --points, "512"]
default: [hybrid-k5, self-k5]
rows:
  # second stages: from the first stage's last checkpoint (--init), 60 minutes, so the two fit the 2-hour budget
  hybrid-k5-moments-ft8192: {init: hybrid-k5-moments, minutes: 60}
  hybrid-k5-moments-ft512: {init: hybrid-k5-moments, minutes: 60}
  hybrid-k5-moments-ft8192-rigid3: {init: hybrid-k5-moments, minutes: 60}
  hybrid-k5-moments-fc128-ft8192: {init: hybrid-k5-moments-fc128, minutes: 60}
  hybrid-k5-moments-pose16-ft8192: {init: hybrid-k5-moments-pose16, minutes: 60}
  small-k5-moments-pose16-2048-ft8192: {init: small-k5-moments-pose16-2048, minutes: 60}
  # pilots: 22 minutes, not scored
  pilot-tiny: {minutes: 22, evaluations: []}
  pilot-small: {minutes: 22, evaluations: []}
  pilot-tiny-noaug: {minutes: 22, evaluations: []}
  pilot-tiny-conv: {minutes: 22, evaluations: []}
  pilot-pose-wide: {minutes: 22, evaluations: []}
  pilot-pose-wide-rigid5: {minutes: 22, evaluations: []}
  pilot-pose-moments: {minutes: 22, evaluations: []}
