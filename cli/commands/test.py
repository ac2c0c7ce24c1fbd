"""`egoflow test`: evaluate a checkpoint (or a baseline) with the paper's metrics."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape
from rich.table import Table

from egoflow.cli.choices import Baseline, InferencePrecision, value
from egoflow.cli.common import check_precision_option, checkpoint_path, console, fail, output_folder, parse_points, \
    seed_number, torch_device
from egoflow.cli import inference_options
from egoflow.cli.outputs import Output, check_outputs, shown
from egoflow.metric_labels import METRIC_LABELS, MOTION_CLASS_LABELS
from egoflow.data.config import DataConfig

# The published protocol, as the run schema's defaults hold it: points per cloud (HPLFlowNet and the paper) and
# the sampling seed. The depth cut is the checkpoint's (egoflow.data.config.evaluation_max_depth).
PUBLISHED_POINTS = DataConfig.model_fields["eval_num_points"].default
PUBLISHED_SEED = DataConfig.model_fields["eval_seed"].default


def parse_iters(items: List[str]) -> List[int]:
    """``--iters 1,5,10`` and ``--iters 1 --iters 5`` (click options take one value each, so no ``--iters 1 5``)."""
    from egoflow.models.config import MAX_ITERS  # late: the models package pulls in torch

    parts = [k.strip() for item in items for k in item.split(",") if k.strip()]
    if not all(k.isdigit() and 1 <= int(k) <= MAX_ITERS for k in parts):
        raise typer.BadParameter(f"{','.join(items)!r}: expected integers K from 1 to {MAX_ITERS}, e.g. "
                                 "--iters 1,5,10")
    return [int(k) for k in parts]


def main(
    checkpoint: Optional[str] = typer.Argument(None, callback=checkpoint_path, metavar="[CHECKPOINT]",
                                               help="Checkpoint of `egoflow fit`, or pretrained:NAME (omit with "
                                                    "--baseline)."),
    data: List[Path] = typer.Option(..., "--data", exists=True, dir_okay=False,
                                    help="Test pair file(s) (schema-v1 HDF5); repeat for several."),
    iters: List[str] = typer.Option([], "--iters", callback=parse_iters, metavar="K[,K...]",
                                    help="Inference iterations K (1 to 100); several give the iterations table: "
                                         "--iters 1,5,10,20,30 (or --iters 1 --iters 5 ...)."),
    baseline: Optional[Baseline] = typer.Option(None, help="Evaluate a baseline instead of a checkpoint."),
    points: str = typer.Option(str(PUBLISHED_POINTS), callback=parse_points, metavar="N|all",
                               help=f"Points per cloud, pc1 and pc2 drawn independently after the depth cut "
                                    f"({PUBLISHED_POINTS}: the published protocol); 'all': every point "
                                    f"(not the published protocol)."),
    seed: int = typer.Option(PUBLISHED_SEED, callback=seed_number,
                             help="Seed of the evaluation sampling (a rerun scores the same points)."),
    repeats: int = typer.Option(1, "--repeats", min=1, metavar="R",
                                help="Score R independent draws of the points, with the seeds SEED, SEED+1, ...: "
                                     "the tables and metrics.json give each metric's mean over the draws and its "
                                     "spread (std, min, max); each draw's files go to seedS/."),
    device: str = typer.Option("cpu", callback=torch_device, help="Torch device."),
    precision: InferencePrecision = typer.Option(InferencePrecision.single,
                                                 help="32-true, or the float32 weights under autocast: bf16-mixed "
                                                      "(CPU, bfloat16 GPUs), 16-mixed (CUDA)."),
    limit: Optional[int] = typer.Option(None, min=1, help="Only the first N pairs."),
    out: Path = typer.Option(Path("runs/test"), "--out", callback=output_folder, help="Folder for metrics.json, per_pair.csv, pictures."),
    save_predictions: bool = typer.Option(False, "--save-predictions",
                                          help="Also write predictions.h5 (predicted flow and pose per pair)."),
    refinement_check: bool = typer.Option(False, "--refinement-check",
                                          help="Also run one refinement step on aligned and on ±0.3 m offset "
                                               "pairs (refinement_check.json): does a step move an aligned "
                                               "pair little and an offset pair back?"),
    trust_checkpoint: bool = typer.Option(False, "--trust-checkpoint",
                                          help="Allow arbitrary pickled objects in CHECKPOINT (only for files "
                                               "you trust: unpickling can run code)."),
    adapt: Optional[int] = inference_options.adapt_option(),
    adapt_lr: Optional[float] = inference_options.adapt_lr_option(),
    refine_pose: Optional[inference_options.PoseRefinement] = inference_options.refine_option(),
    static_fraction: Optional[float] = inference_options.static_fraction_option(),
    static_rule: Optional[inference_options.StaticRule] = inference_options.static_rule_option(),
    refine_flow: Optional[int] = inference_options.refine_flow_option(baselines=True),
    icp_voxel: Optional[float] = typer.Option(None, "--icp-voxel", min=1e-4, metavar="M",
                                              help="--baseline icp: voxel size (m) the clouds are downsampled to "
                                                   "(default: chosen on synthetic pairs, 0.2)."),
    icp_max_distance: Optional[float] = typer.Option(None, "--icp-max-distance", min=1e-4, metavar="M",
                                                     help="--baseline icp: largest distance (m) of a "
                                                          "correspondence (default 1.0)."),
    icp_iterations: Optional[int] = typer.Option(None, "--icp-iterations", min=1, max=10_000, metavar="N",
                                                 help="--baseline icp: iteration cap (default 100)."),
) -> None:
    from egoflow.evaluation.suite import OUTPUT_ENTRIES, TestOptions, run_tests

    if (checkpoint is None) == (baseline is None):
        fail("give either a CHECKPOINT or --baseline " + "|".join(b.value for b in Baseline), code=2)
    for given, flag in ((adapt, "--adapt"), (refine_pose, "--refine-pose")):
        if given is not None and baseline is not None:
            raise typer.BadParameter("applies to a CHECKPOINT's model, not to --baseline", param_hint=f"'{flag}'")
    adaptation, refinement, flow_refinement = inference_options.inference_settings(
        adapt, adapt_lr, refine_pose, static_fraction, static_rule, refine_flow)
    icp = _icp_settings(baseline, icp_voxel, icp_max_distance, icp_iterations)
    if repeats > 1 and points is None:
        raise typer.BadParameter(f"{repeats}: with --points all every draw scores the same points",
                                 param_hint="'--repeats'")
    check_outputs([Output("--out", out, folder=True, entries=OUTPUT_ENTRIES)], [checkpoint, *data])
    import torch

    check_precision_option(precision.value, torch.device(device).type)
    opts = TestOptions(data=data, out=out, points=points, seed=seed, device=device, limit=limit,
                       save_predictions=save_predictions, trust_checkpoint=trust_checkpoint,
                       refinement_check=refinement_check, precision=precision.value, adapt=adaptation,
                       refine_pose=refinement, refine_flow=flow_refinement, icp=icp)
    results = run_tests(opts, checkpoint, iters=iters or [None], baseline=value(baseline), repeats=repeats)
    pairs = [row for row in results[0].per_pair if row.get("seed", seed) == seed]  # one draw's rows
    draws = f", mean over {repeats} draws of the points (seeds {seed}..{seed + repeats - 1})" if repeats > 1 else ""
    _print_table(f"egoflow test ({len(pairs)} pairs{draws})", results, METRIC_LABELS)
    _print_table("static and dynamic points (docs/DESIGN.md, Metrics)", results, MOTION_CLASS_LABELS)
    without_camera = sum("EPE2D" not in row for row in pairs)
    if without_camera:
        console.print(f"note: {without_camera} of {len(pairs)} pairs store no camera projection "
                      "(`proj`, e.g. a KITTI import without --calib): EPE2D and Acc2D "
                      + ("are left out." if without_camera == len(pairs) else
                         "average over the other pairs."))
    # a pair with a pose has static points, dynamic ones or both
    without_pose = sum("EPE3D_static" not in row and "EPE3D_dynamic" not in row for row in pairs)
    if without_pose:
        console.print(f"note: {without_pose} of {len(pairs)} pairs store no ground-truth pose: the "
                      "static and dynamic metrics " + ("are left out." if without_pose == len(pairs)
                                                       else "average over the other pairs."))
    console.print(f"written: {escape(shown(out))}/metrics.json, per_pair.csv, epe3d_histogram.png, "
                  + ("seed*/ (each draw's files and renders)" if repeats > 1 else "render_*.png"),
                  soft_wrap=True, highlight=False)


def _icp_settings(baseline: Optional[Baseline], voxel: Optional[float], distance: Optional[float],
                  iterations: Optional[int]):
    """The ICP baseline's settings: its defaults (egoflow.baselines.ICPConfig) with what was given; an ICP
    option without --baseline icp is refused (exit 2)."""
    import dataclasses

    from egoflow.baselines import ICPConfig

    given = [(flag, field, v) for flag, field, v in (("--icp-voxel", "downsampling_resolution", voxel),
                                                     ("--icp-max-distance", "max_correspondence_distance", distance),
                                                     ("--icp-iterations", "max_iterations", iterations))
             if v is not None]
    if given and baseline is not Baseline.icp:
        raise typer.BadParameter("needs --baseline icp", param_hint=f"'{given[0][0]}'")
    return dataclasses.replace(ICPConfig(), **{field: v for _, field, v in given})


def _print_table(title: str, results, labels: dict[str, str]) -> None:
    """One row per run (over several draws: its mean, then rows of its std, min and max), a column per
    metric of ``labels`` that some run has; nothing when none has any."""
    present = [(k, label) for k, label in labels.items() if any(k in r.means for r in results)]
    if not present:
        return
    table = Table(title=title)
    table.add_column("run")
    for _, label in present:
        table.add_column(escape(label), justify="right")  # "[m]" is not rich markup
    table.add_column("s / pair", justify="right")
    for r in results:
        table.add_row(r.name + " mean" * bool(r.spread), *[f"{r.means[k]:.4f}" if k in r.means else "-"
                                                          for k, _ in present], f"{r.seconds_per_pair:.3f}")
        for what in ("std", "min", "max") if r.spread else ():
            table.add_row(f"  {what}", *[f"{r.spread[k][what]:.4f}" if k in r.spread else "-" for k, _ in present],
                          "", style="dim")
    console.print(table)
