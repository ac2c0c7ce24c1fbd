#!/usr/bin/env bash
# The paper's Table 4 at small scale on the CPU: one fixed synthetic FlyingThings3D-format data set (written
# through the raw-format path and `prep flyingthings`), 9 training runs (3 modes x 3 variants, equal steps,
# seed 0), then `egoflow test` of each run plus ICP and zero flow on the same test pairs.
# Usage: scripts/ablation.sh [OUT=runs/ablation] [PARALLEL_JOBS=2]
set -euo pipefail
out=${1:-runs/ablation}
jobs=${2:-2}
mkdir -p "$out"
if [ ! -f "$out/data/val.h5" ]; then
  egoflow prep synthetic "$out/raw" --raw flyingthings --pairs 240 --seed 1 --overwrite
  egoflow prep flyingthings "$out/raw/subset" --camera-data "$out/raw/camera_data" \
      --unused-files "$out/raw/all_unused_files.txt" --out "$out/data" --preset flyingthings3d_small \
      --workers 0 --overwrite
fi
run() {  # one experiment: fit, then test on the held-out split
  name=$1
  [ -f "$out/$name/test/metrics.json" ] && return 0
  if [ ! -f "$out/$name/trained" ]; then  # a finished fit is not resumed again (fit refuses a run with no step left)
    resume=(); [ -f "$out/$name/checkpoints/last.ckpt" ] && resume=(--resume "$out/$name/checkpoints/last.ckpt")
    OMP_NUM_THREADS=1 egoflow fit --config "configs/experiments/$name.yaml" --data "$out/data/train.h5" \
        --accelerator cpu --devices 1 --out "$out/$name" "${resume[@]}" >> "$out/$name.log" 2>&1
    touch "$out/$name/trained"
  fi
  OMP_NUM_THREADS=1 egoflow test "$out/$name/checkpoints/last.ckpt" --data "$out/data/val.h5" --points 2048 \
      --out "$out/$name/test" >> "$out/$name.log" 2>&1
}
export -f run; export out
ls configs/experiments/ablation-*.yaml | xargs -n1 basename | sed 's/\.yaml$//' | xargs -P "$jobs" -I{} bash -c 'run {}'
for baseline in icp zero; do
  [ -f "$out/$baseline/metrics.json" ] || egoflow test --baseline $baseline --data "$out/data/val.h5" --points 2048 \
      --out "$out/$baseline" > "$out/$baseline.log" 2>&1
done
python -m egoflow.training.report "$out"
