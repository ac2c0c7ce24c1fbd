# The plan of `scripts/study.py flyingthings_table4` (docs/evidence/flyingthings_table4.md): Table 4 on
# FlyingThings3D-like scenes at the published protocol, on the CPU. One fixed data set (400 train / 100 test
# pairs, seed 11); full / hybrid / self x total / K=1 / K=5 / K=5 converging, K=5 at lr 1e-4 and with Xavier pose
# init, equal budgets, training and testing at 512 points per cloud; second seeds of the rows the claims rest on;
# ICP and zero flow; the K_i sweep 1/5/10/20/30 of the K=5 models.
out: runs/ft
jobs: 2
prepare:
  done: data/val.h5
  commands:
    - [prep, synthetic, "{out}/data", --scenes, flyingthings, --pairs, "500", --seed, "11", --val-fraction, "0.2"]
fit: [--data, "{out}/data/train.h5", --accelerator, cpu, --devices, "1"]
evaluations:
  test: {options: [--data, "{out}/data/val.h5", --points, "512", --refinement-check]}
  iters:   # the inference-iterations table of the K=5 models
    options: [--data, "{out}/data/val.h5", --points, "512", --iters, "1,5,10,20,30"]
    done: residual_vs_step.png
    runs: [hybrid-k5-conv, hybrid-k5, self-k5-conv, self-k5]
# ICP at the settings this study's page reports (5 cm voxels, 50 iterations), not the baseline's defaults
# (docs/guide/evaluation.md), so that a rerun gives the page's rows.
baselines:
  icp: [--data, "{out}/data/val.h5", --points, "512", --icp-voxel, "0.05", --icp-iterations, "50"]
  zero: [--data, "{out}/data/val.h5", --points, "512"]
report: [egoflow.evaluation.study_report, "{out}"]
rows:   # a budget check, not an equal-budget row: does twice the budget learn the ego-motion?
  hybrid-k5-600steps: {row: hybrid-k5, continue: hybrid-k5, max_steps: 600}
  self-k5-600steps: {row: self-k5, continue: self-k5, max_steps: 600}
# Most informative first, so a study cut short still says most: the K=5 hybrid and self rows the claims rest on,
# Xavier pose init against zero, the paper's lr against 1e-3, the rest of Table 4, then the second seeds.
default: [hybrid-k5-conv, hybrid-k5, self-k5-conv, self-k5, hybrid-k5-xavier, hybrid-k5-lr1e-4,
          hybrid-k1, self-k1, hybrid-total, self-total, full-total, full-k1, full-k5,
          hybrid-k5-seed1, self-k5-seed1, self-k5-lr1e-4, full-k5-conv,
          hybrid-k5-conv-seed1, self-k5-conv-seed1, hybrid-k1-seed1, self-k1-seed1,
          hybrid-k5-600steps, self-k5-600steps]
