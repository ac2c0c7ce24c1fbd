# The plan of `scripts/study.py gradient_path` (docs/evidence/gradient_path.md): the learning check with the
# moved cloud's lattice a constant of the positions (constant.yaml, the default) against
# train.refine.lattice_gradient: true (lattice_gradient.yaml), pairwise, for several modes, K and seeds, on the
# 8 training pairs of 10 FlyingThings3D-like pairs. A check is named MODE-kK-sSEED-ROW.
out: runs/gradient_path
jobs: 2
prepare:
  done: data/train.h5
  commands:
    - [prep, synthetic, "{out}/data", --scenes, flyingthings, --pairs, "10", --seed, "7"]
checks:
  options: [--data, "{out}/data/train.h5", --steps, "{steps}"]
  steps: 200
  rows: [constant, lattice_gradient]
  settings: [[hybrid, 5, 0], [self, 5, 0], [full, 2, 1], [hybrid, 1, 0], [hybrid, 5, 1], [self, 5, 1], [full, 2, 2],
             [self, 1, 0]]
