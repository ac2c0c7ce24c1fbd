"""The synthetic measurements that chose the settings of `--adapt`, `--refine-pose icp`, `--refine-flow` and the ICP baseline
(docs/guide/evaluation.md): the shipped model, or ICP alone, on synthetic pairs whose seed no shipped model was
trained or studied on, never on real pairs.

    python -m egoflow.cli.app prep synthetic /tmp/syn41 --scenes flyingthings --pairs 12 --seed 41
    python scripts/test_time_sweep.py adapt /tmp/syn41/train.h5 --lrs 1e-5,3e-5,1e-4,3e-4 --steps 10,30
    python scripts/test_time_sweep.py refine /tmp/syn41/train.h5 --fractions 0.1,0.2,0.3,0.5,0.7,0.9 \
        --correspondence 0.2,0.5
    python scripts/test_time_sweep.py refine /tmp/syn41/train.h5 --fractions 0.3 --correspondence 0.2 \
        --rules residual,nearer
    python scripts/test_time_sweep.py icp /tmp/syn43/train.h5 --limit 100 --correspondence 0.2,0.5,1.0,2.0 \
        --voxels 0.05,0.1 --iterations 30,50,100
    python scripts/test_time_sweep.py refine-flow /tmp/syn41/train.h5 --limit 12 \
        --checkpoint pretrained:ft-kittilike-hybrid-small --rules nearer --flow-steps 50,100,150 \
        --flow-lrs 0.01,0.03,0.1 --smoothness 1,3,5,10

Each prints one Markdown row per setting: the harness's mean metrics over the pairs and the seconds per pair.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time
from pathlib import Path

import torch

from egoflow import metrics
from egoflow.metric_labels import EVALUATION_LABELS, METRIC_LABELS
from egoflow.baselines import ICPConfig
from egoflow.flow_refinement import FlowRefinementSettings, flow_refined_predictor
from egoflow.pose_refinement import REFINEMENT_ICP, PoseRefinementSettings, refined_predictor
from egoflow.test_time import adaptation_steps
from egoflow.evaluation.harness import evaluate
from egoflow.data.config import evaluation_max_depth
from egoflow.evaluation.loading import eval_dataset, load_network
from egoflow.evaluation.predictors import baseline_predictor, network_predictor

COLUMNS = ("EPE3D", "Acc3D_strict", "Acc3D_relax", "Outliers3D", "ROE", "RLE")


FLOW_COLUMNS = ("EPE3D", "Acc3D_strict", "Acc3D_relax", "EPE3D_static", "EPE3D_dynamic")


def _row(name: str, means: dict, seconds: float, columns=COLUMNS) -> str:
    return f"| {name} | " + " | ".join(f"{means[k]:.4f}" for k in columns) + f" | {seconds:.2f} |"


def sweep_adaptation(args, loaded, dataset) -> None:
    lrs = [float(x) for x in args.lrs.split(",")]
    checkpoints = sorted(int(x) for x in args.steps.split(","))
    header = "| lr, steps | " + " | ".join(METRIC_LABELS[k] for k in COLUMNS) + " | s / pair |"
    print(header)
    print("|" + "---|" * (len(COLUMNS) + 2), flush=True)
    base = evaluate("none", network_predictor(loaded, None), dataset, progress=False)
    print(_row("no adaptation", base.means, base.seconds_per_pair), flush=True)
    for lr in lrs:
        accumulators = {s: metrics.MetricAccumulator() for s in checkpoints}
        seconds = {s: 0.0 for s in checkpoints}
        for sample in dataset:
            pc1, pc2 = sample["pc1"][None], sample["pc2"][None]
            start = time.perf_counter()
            for step, (adapted, _) in enumerate(adaptation_steps(loaded.network, pc1, pc2, lr), start=1):
                if step in accumulators:
                    with torch.no_grad():
                        out = adapted(pc1, pc2)
                    seconds[step] += time.perf_counter() - start
                    accumulators[step].add(metrics.pair_metrics(pc1[0], out.flow[0], sample["flow"],
                                                                pose_pred=out.pose[0], pose_gt=sample["pose"]))
                if step >= checkpoints[-1]:
                    break
        for step in checkpoints:
            # The seconds to step s include the prediction at every earlier checkpoint: an upper bound.
            print(_row(f"{lr:g}, {step}", accumulators[step].means(), seconds[step] / len(dataset)), flush=True)


def sweep_refinement(args, loaded, dataset) -> None:
    rules = args.rules.split(",")
    print("| static fraction, residual, ICP max. correspondence, voxel" + (", static rule" if len(rules) > 1 else "")
          + " | " + " | ".join(METRIC_LABELS[k] for k in COLUMNS)
          + " | s / pair |")
    print("|" + "---|" * (len(COLUMNS) + 2), flush=True)
    base = network_predictor(loaded, None)
    result = evaluate("none", base, dataset, progress=False)
    print(_row("no refinement", result.means, result.seconds_per_pair), flush=True)
    for distance in (float(x) for x in args.correspondence.split(",")):
        for voxel in (float(x) for x in (args.voxels or str(REFINEMENT_ICP.downsampling_resolution)).split(",")):
            icp = dataclasses.replace(REFINEMENT_ICP, max_correspondence_distance=distance,
                                      downsampling_resolution=voxel)
            for fraction in (float(x) for x in args.fractions.split(",")):
                for residual in ("keep", "recompute"):
                    for rule in rules:
                        settings = PoseRefinementSettings(static_fraction=fraction, residual=residual, icp=icp,
                                                          static_rule=rule)
                        result = evaluate("icp", refined_predictor(base, settings), dataset, progress=False)
                        name = f"{fraction:g}, {residual}, {distance:g} m, {voxel:g} m" + (f", {rule}" if len(rules) > 1 else "")
                        print(_row(name, result.means, result.seconds_per_pair), flush=True)


class _Replay:
    """A predictor that returns, pair by pair, what another predictor returned: the costly start (the network,
    its adaptation, ICP) runs once for every setting of the flow refinement."""

    def __init__(self, predictor, dataset):
        self.outputs, self.seconds = [], 0.0
        for sample in dataset:
            start = time.perf_counter()
            with torch.no_grad():
                self.outputs.append(predictor(sample["pc1"][None], sample["pc2"][None]))
            self.seconds += time.perf_counter() - start
        self.seconds /= len(self.outputs)
        self.index = 0

    def __call__(self, pc1, pc2):
        out = self.outputs[self.index % len(self.outputs)]
        self.index += 1
        return out


def sweep_flow_refinement(args, loaded, dataset) -> None:
    """`--refine-flow` after the start ``--adapt-steps`` (0: none) and `--refine-pose icp` with the first of
    ``--rules`` (or no ICP with ``--rules none``). The seconds are the refinement's alone."""
    rule = args.rules.split(",")[0]
    start = network_predictor(loaded, None)
    if args.adapt_steps:
        from egoflow.test_time import AdaptationSettings, adapted_predictor

        start = adapted_predictor(loaded.network, AdaptationSettings(steps=args.adapt_steps))
    if rule != "none":
        start = refined_predictor(start, PoseRefinementSettings(static_rule=rule))
    replay = _Replay(start, dataset)
    header = "| steps, lr, smoothness, neighbours | " + " | ".join(EVALUATION_LABELS[k] for k in FLOW_COLUMNS)
    print(header + " | s / pair |")
    print("|" + "---|" * (len(FLOW_COLUMNS) + 2), flush=True)
    result = evaluate("start", replay, dataset, progress=False)
    print(_row("start" + (f" (adapt {args.adapt_steps})" if args.adapt_steps else "") + f", icp {rule}",
               result.means, replay.seconds, FLOW_COLUMNS), flush=True)
    grid = itertools.product((int(x) for x in args.flow_steps.split(",")), (float(x) for x in args.flow_lrs.split(",")),
                             (float(x) for x in args.smoothness.split(",")), (int(x) for x in args.neighbours.split(",")))
    for steps, lr, smoothness, neighbours in grid:
        settings = FlowRefinementSettings(steps=steps, lr=lr, smoothness=smoothness, neighbours=neighbours)
        result = evaluate("flow", flow_refined_predictor(replay, settings), dataset, progress=False)
        print(_row(f"{steps}, {lr:g}, {smoothness:g}, {neighbours}", result.means, result.seconds_per_pair,
                   FLOW_COLUMNS), flush=True)


def sweep_icp(args, dataset) -> None:
    """The ICP baseline (identity start, all points) at every setting; the default settings row first."""
    print("| max. correspondence, voxel, iterations | " + " | ".join(METRIC_LABELS[k] for k in COLUMNS) + " | s / pair |")
    print("|" + "---|" * (len(COLUMNS) + 2), flush=True)
    for distance in (float(x) for x in args.correspondence.split(",")):
        for voxel in (float(x) for x in (args.voxels or str(ICPConfig().downsampling_resolution)).split(",")):
            for iterations in (int(x) for x in args.iterations.split(",")):
                cfg = ICPConfig(max_correspondence_distance=distance, downsampling_resolution=voxel,
                                max_iterations=iterations)
                result = evaluate("icp", baseline_predictor("icp", icp=cfg), dataset, progress=False)
                default = " (default)" if cfg == ICPConfig() else ""
                print(_row(f"{distance:g} m, {voxel:g} m, {iterations}{default}", result.means,
                           result.seconds_per_pair), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("adapt", "refine", "icp", "refine-flow"))
    parser.add_argument("data", type=Path)
    parser.add_argument("--checkpoint", default="pretrained:ft-hybrid-tiny")
    parser.add_argument("--points", type=int, default=8192)
    parser.add_argument("--limit", type=int, default=10)
    parser.add_argument("--lrs", default="1e-5,3e-5,1e-4,3e-4")
    parser.add_argument("--steps", default="10,30")
    parser.add_argument("--fractions", default="0.5,0.7,0.9")
    parser.add_argument("--correspondence", default="0.5", help="ICP's maximum correspondence distances (m)")
    parser.add_argument("--voxels", default=None,
                        help="ICP's downsampling voxel sizes (m; default: the baseline's, or the refinement's)")
    parser.add_argument("--iterations", default="50", help="icp: ICP's iteration caps")
    parser.add_argument("--rules", default="residual",
                        help="refine: static rules (residual, nearer); refine-flow: the start's (or none: no ICP)")
    parser.add_argument("--adapt-steps", type=int, default=0, help="refine-flow: --adapt steps of the start")
    parser.add_argument("--flow-steps", default="100", help="refine-flow: Adam steps")
    parser.add_argument("--flow-lrs", default="0.1", help="refine-flow: Adam step sizes (m)")
    parser.add_argument("--smoothness", default="5", help="refine-flow: weights λ of the neighbour term")
    parser.add_argument("--neighbours", default="8", help="refine-flow: neighbours per point")
    args = parser.parse_args()
    torch.set_num_threads(1)
    dataset = eval_dataset([args.data], args.points, evaluation_max_depth(None), seed=0, limit=args.limit)
    if args.what == "icp":
        sweep_icp(args, dataset)
        return
    loaded = load_network(args.checkpoint)
    {"adapt": sweep_adaptation, "refine": sweep_refinement,
     "refine-flow": sweep_flow_refinement}[args.what](args, loaded, dataset)


if __name__ == "__main__":
    main()
