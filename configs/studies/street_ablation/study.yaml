# The plan of `scripts/study.py street_ablation` (docs/evidence/street_ablation.md): the paper's Table 4 at small
# scale on the CPU. One fixed synthetic FlyingThings3D-format data set, written through the raw-format path and
# `prep flyingthings`; the 9 rows (3 modes x total / K=1 / K=5, equal steps, seed 0); `egoflow test` of each on
# the held-out split beside ICP and zero flow; the report's tables.
out: runs/ablation
jobs: 2
prepare:
  done: data/val.h5
  commands:
    - [prep, synthetic, "{out}/raw", --raw, flyingthings, --pairs, "240", --seed, "1", --overwrite]
    - [prep, flyingthings, "{out}/raw/subset", --camera-data, "{out}/raw/camera_data", --unused-files,
       "{out}/raw/all_unused_files.txt", --out, "{out}/data", --preset, flyingthings3d_small, --workers, "0",
       --overwrite]
fit: [--data, "{out}/data/train.h5", --accelerator, cpu, --devices, "1"]
evaluations:
  test: {options: [--data, "{out}/data/val.h5", --points, "2048"]}
# ICP at the settings this study's page reports (5 cm voxels, 50 iterations), not the baseline's defaults
# (docs/guide/evaluation.md), so that a rerun gives the page's rows.
baselines:
  icp: [--data, "{out}/data/val.h5", --points, "2048", --icp-voxel, "0.05", --icp-iterations, "50"]
  zero: [--data, "{out}/data/val.h5", --points, "2048"]
report: [egoflow.evaluation.study_report, "{out}"]
default: [full-k1, full-k5, full-total, hybrid-k1, hybrid-k5, hybrid-total, self-k1, self-k5, self-total]
