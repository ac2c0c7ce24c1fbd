#!/usr/bin/env bash
# Score checkpoints and baselines on the real FlyingThings3D pairs of the real-data samples (docs/evidence/real_data.md)
# at the published protocol: 8192 points per cloud, three independent draws (seeds 0, 1, 2), then one table.
#
#   scripts/real_data.sh REAL_PAIRS OUT [ROW ...]
#
# REAL_PAIRS is HPLFlowNet's processed folder (its train/ holds <id>/{pc1,pc2,Rt_rel}.npy). A row is done once
# OUT/ROW/metrics.json exists, so a rerun goes on where it stopped. Rows (default: every row below):
#   shipped, shipped-refine, shipped-refine-recompute, icp, icp-5cm-50 (the study pages' ICP settings), zero,
#   nsfp-fast (one draw), shipped-adapt4, shipped-adapt4-refine (4 adaptation steps cost ~5 s per pair on one
#   core: ~10 minutes a row); shipped-refine-nearer, shipped-adapt4-refine-nearer (--static-rule nearer) and nsfp
#   (one draw, ~40 CPU-minutes) only when named. A shipped*, icp or zero row with -flowN appended (e.g.
#   shipped-adapt4-refine-nearer-flow150, icp-flow150) adds --refine-flow N; shipped-flowN is --refine-flow N
#   alone. The shipped* rows score pretrained:ft-hybrid-tiny, or the checkpoint in the environment variable MODEL
#   (give it an OUT of its own).
set -euo pipefail
[ $# -ge 2 ] || { sed -n 2,15p "$0" | sed 's/^# \{0,1\}//'; exit 2; }
real=$1 out=$2; shift 2
rows=("$@")
[ ${#rows[@]} -gt 0 ] || rows=(shipped shipped-refine shipped-refine-recompute icp icp-5cm-50 zero nsfp-fast
                               shipped-adapt4 shipped-adapt4-refine)
export OMP_NUM_THREADS=1
model=${MODEL:-pretrained:ft-hybrid-tiny}
[ -f "$out/data/train.h5" ] || egoflow prep hplflownet "$real" --dataset flyingthings3d --out "$out/data"
for row in "${rows[@]}"; do
    flow=()
    base=$row
    if [[ $row =~ ^(shipped.*|icp|zero)-flow([0-9]+)$ ]]; then
        base=${BASH_REMATCH[1]} flow=(--refine-flow "${BASH_REMATCH[2]}")
    fi
    case $base in
        shipped)                  args=("$model" --repeats 3) ;;
        shipped-refine)           args=("$model" --refine-pose icp --repeats 3) ;;
        shipped-refine-recompute) args=("$model" --refine-pose icp-recompute --repeats 3) ;;
        icp|zero)                 args=(--baseline "$base" --repeats 3) ;;
        icp-5cm-50)               args=(--baseline icp --icp-voxel 0.05 --icp-iterations 50 --repeats 3) ;;
        nsfp-fast|nsfp)           args=(--baseline "$row") ;;
        shipped-adapt4)           args=("$model" --adapt 4 --repeats 3) ;;
        shipped-adapt4-refine)    args=("$model" --adapt 4 --refine-pose icp --repeats 3) ;;
        shipped-refine-nearer)    args=("$model" --refine-pose icp --static-rule nearer --repeats 3) ;;
        shipped-adapt4-refine-nearer) args=("$model" --adapt 4 --refine-pose icp --static-rule nearer --repeats 3) ;;
        *) echo "error: unknown row $row" >&2; exit 2 ;;
    esac
    [ -f "$out/$row/metrics.json" ] && continue
    echo "== $row"
    egoflow test "${args[@]}" "${flow[@]}" --data "$out/data/train.h5" --out "$out/$row"
done
python3 - "$out" "${rows[@]}" <<'PY'
import json, sys
from pathlib import Path
out, rows = Path(sys.argv[1]), sys.argv[2:]
keys = ["EPE3D", "Acc3D_strict", "Acc3D_relax", "Outliers3D", "ROE", "RLE", "EPE3D_static", "EPE3D_dynamic",
        "Acc3D_relax_static", "Acc3D_relax_dynamic", "EPE3D_mean_sd"]
print("| row | draws | " + " | ".join(keys) + " | s / pair |")
print("|---|---|" + "---|" * (len(keys) + 1))
for row in rows:
    m = json.loads((out / row / "metrics.json").read_text())
    spread = m.get("spread", {})
    def cell(k):
        if k not in m["metrics"]:
            return ""
        s = spread.get(k, {}).get("std")
        return f"{m['metrics'][k]:.3f}" + (f" ± {s:.3f}" if s is not None else "")
    print(f"| {row} | {len(m.get('seeds', [])) or 1} | " + " | ".join(cell(k) for k in keys)
          + f" | {m['seconds_per_pair']:.2f} |")
PY
