#!/usr/bin/env bash
# The CPU recipe's study (docs/evidence/cpu_recipe.md): configs/experiments/cpu-{hybrid,self}-k5.yaml trained
# on the fixed FlyingThings3D-like study set (prep synthetic --scenes flyingthings --pairs 500 --seed 11:
# 400 train / 100 held-out pairs), each 3600 steps capped at 120 minutes of training time on one core,
# validated every 4 epochs; scored on the held-out pairs at the published protocol (8192 points) and at the
# training count (512), with the K_i sweep 1/5/10/20/30; ICP and zero flow at both protocols.
# Resumable: a step that is done is skipped, an interrupted fit goes on from its last checkpoint.
# The pilots the recipe was chosen from: scripts/cpu_recipe.sh OUT --pilots (configs/experiments/cpu-pilot-*.yaml,
# 22 minutes each, two at a time, not scored: their validation curves are the comparison).
# Table 4's other rows at the recipe: RUN = cpu-{hybrid,self}-{total,k1}, and cpu-{hybrid,self}-k5-seed1; the
# first-moments pose descriptor: RUN = cpu-{hybrid,self}-k5-moments; its hybrid row at 7000 steps: cpu-hybrid-k5-moments-long;
# trained at 2048 points: cpu-hybrid-k5-moments-2048; its 3600 steps at 512 points, then 60 minutes at 8192 points
# (a second stage, initialised from the first): cpu-hybrid-k5-moments-ft8192; the same stage at 512 points: -ft512;
# with the rigid loss weighted 3: -ft8192-rigid3; the row with a 128-unit pose layer: cpu-hybrid-k5-moments-fc128-ft8192;
# with 16-channel pose lattice layers as well: cpu-hybrid-k5-moments-pose16-ft8192.
# Usage: scripts/cpu_recipe.sh [OUT=runs/cpu] [--pilots [PILOT ...] | RUN ...]
#   RUN: a config name, optionally with -seedN; PILOT: a pilot's config name (default: the first four).
set -euo pipefail
out=${1:-runs/cpu}; shift || true
runs=("$@"); [ ${#runs[@]} -gt 0 ] || runs=(cpu-hybrid-k5 cpu-self-k5)
minutes=${MINUTES:-120}
pilots=0; [ "${runs[0]}" = --pilots ] && { pilots=1; minutes=${MINUTES:-22}; runs=("${runs[@]:1}")
  [ ${#runs[@]} -gt 0 ] || runs=(cpu-pilot-tiny cpu-pilot-small cpu-pilot-tiny-noaug cpu-pilot-tiny-conv); }
mkdir -p "$out"
[ -f "$out/data/val.h5" ] || egoflow prep synthetic "$out/data" --scenes flyingthings --pairs 500 --seed 11 \
    --val-fraction 0.2
export OMP_NUM_THREADS=1
fit() {  # RUN: train (or go on training) one row
  local name=${1%-seed*} seed=0 dir=$out/$1 budget=$minutes resume=() start=()
  [[ $1 == *-seed* ]] && seed=${1##*-seed}
  [ -f "$dir/trained" ] && return 0
  if [[ $name == *-ft[0-9]* ]]; then  # a second stage: from the first stage's last checkpoint, 60 minutes
    local first=${name%-ft[0-9]*}; [ "$seed" = 0 ] || first+=-seed$seed
    fit "$first" || return 1
    start=(--init "$out/$first/checkpoints/last.ckpt"); budget=60
  fi
  [ -f "$dir/checkpoints/last.ckpt" ] && { resume=(--resume "$dir/checkpoints/last.ckpt"); start=(); }
  egoflow fit --config "$name" --seed "$seed" --data "$out/data/train.h5" --val "$out/data/val.h5" \
      --max-minutes "$budget" --accelerator cpu --devices 1 --out "$dir" "${start[@]}" "${resume[@]}" \
      >> "$dir.log" 2>&1 || return 1  # (xargs' shells do not inherit set -e)
  touch "$dir/trained"
}
score() {  # RUN: both protocols and the K_i sweep of the last checkpoint
  dir=$out/$1; ckpt=$dir/checkpoints/last.ckpt; val=$out/data/val.h5
  check=(--refinement-check); [[ $1 == *total* ]] && check=()  # total flow: no refinement steps
  [ -f "$dir/test-8192/metrics.json" ] || egoflow test "$ckpt" --data "$val" --out "$dir/test-8192" \
      >> "$dir.log" 2>&1 || return 1
  [ -f "$dir/test/metrics.json" ] || egoflow test "$ckpt" --data "$val" --points 512 "${check[@]}" \
      --out "$dir/test" >> "$dir.log" 2>&1 || return 1
  [[ $1 == *total* ]] && return 0
  [ -f "$dir/iters/epe3d_histogram.png" ] || egoflow test "$ckpt" --data "$val" --points 512 --iters 1,5,10,20,30 \
      --out "$dir/iters" >> "$dir.log" 2>&1
}
baselines() {
  for b in icp zero; do
    [ -f "$out/$b-8192/metrics.json" ] || egoflow test --baseline $b --data "$out/data/val.h5" --out "$out/$b-8192" \
        > "$out/$b-8192.log" 2>&1
    [ -f "$out/$b/metrics.json" ] || egoflow test --baseline $b --data "$out/data/val.h5" --points 512 \
        --out "$out/$b" > "$out/$b.log" 2>&1
  done
}
export -f fit score; export out minutes
if [ $pilots = 1 ]; then
  printf '%s\n' "${runs[@]}" | xargs -P 2 -I{} bash -c 'fit {}'
  exit 0
fi
# the rows side by side, one core each; then the scores
printf '%s\n' "${runs[@]}" | xargs -P 2 -I{} bash -c 'fit {} && score {}'
baselines
