#!/usr/bin/env bash
# Table 4 on FlyingThings3D-like scenes at the published protocol, on the CPU (docs/evidence/flyingthings_table4.md).
# One fixed data set (`prep synthetic --scenes flyingthings`, 400 train / 100 test pairs, seed 11), the
# configs/experiments/ft-*.yaml (full / hybrid / self x total / K=1 / K=5 / K=5 converging; K=5 at lr 1e-4 and
# with Xavier pose init), equal budgets, training and testing at 512 points per cloud; second seeds of the rows
# the claims rest on; ICP and zero flow;
# K_i sweeps 1/5/10/20/30 with the per-step table and the one-step check for the K=5 models.
# Every step skips what is already done, so an interrupted study resumes where it stopped.
# Usage: scripts/ablation_ft.sh [OUT=runs/ft] [PARALLEL_JOBS=2]
set -euo pipefail
out=${1:-runs/ft}
jobs=${2:-2}
points=512
mkdir -p "$out"
[ -f "$out/data/val.h5" ] || egoflow prep synthetic "$out/data" --scenes flyingthings --pairs 500 --seed 11 \
    --val-fraction 0.2
score() {  # DIR: test DIR's last checkpoint on the held-out split at the training point count
  OMP_NUM_THREADS=1 egoflow test "$1/checkpoints/last.ckpt" --data "$out/data/val.h5" --points $points \
      --out "$1/test" --refinement-check >> "$1.log" 2>&1
}
run() {  # NAME [SEED]: fit, then score
  name=$1; seed=${2:-0}; dir=$out/$name$([ "$seed" = 0 ] || echo "-seed$seed")
  [ -f "$dir/test/metrics.json" ] && return 0
  if [ ! -f "$dir/trained" ]; then  # a finished fit is not resumed again (fit refuses a run with no step left)
    resume=(); [ -f "$dir/checkpoints/last.ckpt" ] && resume=(--resume "$dir/checkpoints/last.ckpt")
    OMP_NUM_THREADS=1 egoflow fit --config "$name" --seed "$seed" --data "$out/data/train.h5" \
        --accelerator cpu --devices 1 --out "$dir" "${resume[@]}" >> "$dir.log" 2>&1
    touch "$dir/trained"
  fi
  score "$dir"
}
sweep() {  # NAME: the inference-iterations table of a K=5 model
  dir=$out/$1
  [ -f "$dir/iters/residual_vs_step.png" ] && return 0
  [ -f "$dir/checkpoints/last.ckpt" ] || return 0
  OMP_NUM_THREADS=1 egoflow test "$dir/checkpoints/last.ckpt" --data "$out/data/val.h5" --points $points \
      --iters 1,5,10,20,30 --out "$dir/iters" >> "$dir.log" 2>&1
}
longer() {  # NAME STEPS: NAME's seed-0 run continued to STEPS steps (a budget check, not an equal-budget row)
  name=$1; steps=$2; dir=$out/$name-${steps}steps
  [ -f "$dir/test/metrics.json" ] && return 0
  [ -f "$out/$name/checkpoints/last.ckpt" ] || return 0
  if [ ! -f "$dir/trained" ]; then
    from=$out/$name/checkpoints/last.ckpt; [ -f "$dir/checkpoints/last.ckpt" ] && from=$dir/checkpoints/last.ckpt
    OMP_NUM_THREADS=1 egoflow fit --config "$name" --max-steps "$steps" --data "$out/data/train.h5" \
        --accelerator cpu --devices 1 --out "$dir" --resume "$from" >> "$dir.log" 2>&1
    touch "$dir/trained"
  fi
  score "$dir"
}
baselines() {
  for baseline in icp zero; do
    [ -f "$out/$baseline/metrics.json" ] || OMP_NUM_THREADS=1 egoflow test --baseline $baseline \
        --data "$out/data/val.h5" --points $points --out "$out/$baseline" > "$out/$baseline.log" 2>&1
  done
}
export -f score run sweep longer baselines; export out points
# Most informative first, so a study cut short still says most: the K=5 hybrid and self rows the claims rest
# on, the paper's lr against 1e-3, the rest of Table 4, then the second seeds.
{
  echo baselines
  for row in hybrid-k5-conv hybrid-k5 self-k5-conv self-k5; do echo "run ft-$row 0 && sweep ft-$row"; done
  echo "run ft-hybrid-k5-xavier 0"  # pose_init xavier against ft-hybrid-k5's zero
  echo "run ft-hybrid-k5-lr1e-4 0"  # the paper's lr against 1e-3
  for row in hybrid-k1 self-k1 hybrid-total self-total full-total full-k1 full-k5; do echo "run ft-$row 0"; done
  for row in hybrid-k5 self-k5; do echo "run ft-$row 1"; done  # second seeds of the claims' rows
  echo "run ft-self-k5-lr1e-4 0"
  echo "run ft-full-k5-conv 0"
  for row in hybrid-k5-conv self-k5-conv hybrid-k1 self-k1; do echo "run ft-$row 1"; done
  for row in hybrid-k5 self-k5; do echo "longer ft-$row 600"; done  # does twice the budget learn the ego-motion?
} | xargs -P "$jobs" -I{} bash -c '{}'
python -m egoflow.training.report "$out"
