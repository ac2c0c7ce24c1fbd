#!/usr/bin/env bash
# The gradient path through the moved cloud's lattice (docs/DESIGN.md "Deliberate differences"): the learning
# check with the lattice a constant of the positions (the default, as the authors' code) against
# train.refine.lattice_gradient: true, pairwise, for several modes, K and seeds, on 8 FlyingThings3D-like pairs.
# Every run skips what is already done. Usage: scripts/gradient_path.sh [OUT=runs/gradient_path] [JOBS=2] [STEPS=200]
set -euo pipefail
out=${1:-runs/gradient_path}
jobs=${2:-2}
steps=${3:-200}
mkdir -p "$out"
[ -f "$out/data/train.h5" ] || egoflow prep synthetic "$out/data" --scenes flyingthings --pairs 10 --seed 7 > /dev/null
printf 'train:\n  refine:\n    lattice_gradient: true\n  divergence_factor: null\n' > "$out/lattice_gradient.yaml"
printf 'train:\n  divergence_factor: null\n' > "$out/constant.yaml"
check() {  # MODE K SEED PATH: one learning check, its summary in $out/MODE-kK-sSEED-PATH/learning_check.json
  dir=$out/$1-k$2-s$3-$4
  [ -f "$dir/learning_check.json" ] && return 0
  rm -rf "$dir"
  # exit 1 is a failed check, which is a result here; only a crash (no summary) is an error
  OMP_NUM_THREADS=1 egoflow check-learning --data "$out/data/train.h5" --config "$out/$4.yaml" --mode "$1" \
      --iters "$2" --seed "$3" --steps "$steps" --out "$dir" > "$dir.log" 2>&1 || [ -f "$dir/learning_check.json" ]
}
export -f check; export out steps
for run in "hybrid 5 0" "self 5 0" "full 2 1" "hybrid 1 0" "hybrid 5 1" "self 5 1" "full 2 2" "self 1 0"; do
  for path in constant lattice_gradient; do echo "check $run $path"; done
done | xargs -P "$jobs" -I{} bash -c '{}'
python - "$out" <<'PY'
import json, sys
from pathlib import Path
root = Path(sys.argv[1])
print("| run | path | EPE3D | ROE | RLE | EPE3D / zero | ROE / zero | RLE / zero | passed |\n|---|---|---|---|---|---|---|---|---|")
for f in sorted(root.glob("*/learning_check.json")):
    s = json.loads(f.read_text()); name = f.parent.name
    run, path = name.rsplit("-", 1) if not name.endswith("lattice_gradient") else (name[:-17], "lattice_gradient")
    t, r = s["trained"], s["ratio"]
    print(f"| {run} | {path} | {t['EPE3D']:.3f} | {t['ROE']:.3f} | {t['RLE']:.3f} | {r['EPE3D']:.2f} | {r['ROE']:.2f} | {r['RLE']:.2f} | {s['passed']} |")
PY
