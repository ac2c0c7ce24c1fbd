"""`egoflow predict`: scene flow, ego-motion and non-rigid flow for your own pair of clouds (or a pair file)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer

from egoflow.cli.choices import Frame, InferencePrecision
from egoflow.cli.common import check_precision_option, checkpoint_path, console, fail, iteration_count, output_file, \
    parse_points, seed_number, torch_device
from egoflow.cli import inference_options
from egoflow.cli.outputs import Output, check_outputs, shown
from egoflow.prediction_files import SUFFIXES, write_prediction, write_prediction_pairs


def main(
    checkpoint: str = typer.Argument(..., callback=checkpoint_path, metavar="CKPT",
                                     help="Checkpoint of `egoflow fit` or `egoflow import-checkpoint`, or "
                                          "pretrained:NAME."),
    pc1: Optional[Path] = typer.Argument(None, exists=True, dir_okay=False, help="First cloud: .npy (N×3, or N×≥3: x, y, z first), .ply, .pcd, "
                                                    "or KITTI Velodyne .bin."),
    pc2: Optional[Path] = typer.Argument(None, exists=True, dir_okay=False, help="Second cloud, any of the same formats."),
    out: Path = typer.Option(..., "--out", callback=output_file, help="Output file: .npz, .ply (PC1 with the flow per vertex) or .h5 "
                                                "(as `egoflow test --save-predictions`)."),
    data: Optional[Path] = typer.Option(None, "--data", exists=True, dir_okay=False,
                                        help="Instead of PC1 PC2: every pair of this schema-v1 pair file "
                                             "(HPL frame, the depth cut of `egoflow test`); --out must be .h5."),
    frame: Frame = typer.Option(Frame.hpl, help="Axes of the input clouds: hpl (x left, y up, z forward), opencv "
                                          "(x right, y down, z forward) or lidar (x forward, y left, z up). "
                                          "Outputs are in the same frame."),
    points: str = typer.Option("all", callback=parse_points, metavar="all|N",
                               help="all: every point of PC1 and PC2; N: N points of each, drawn as the protocol "
                                    "does (all of a cloud with fewer)."),
    iters: Optional[int] = typer.Option(None, callback=iteration_count,
                                        help="Pose refinement steps K, 0 to 100 (default: the model's)."),
    seed: int = typer.Option(0, callback=seed_number, help="Seed of the --points draw."),
    device: str = typer.Option("cpu", callback=torch_device, help="Torch device, e.g. cpu or cuda."),
    precision: InferencePrecision = typer.Option(InferencePrecision.single,
                                                 help="32-true, or the float32 weights under autocast: bf16-mixed "
                                                      "(CPU, bfloat16 GPUs), 16-mixed (CUDA)."),
    trust_checkpoint: bool = typer.Option(False, "--trust-checkpoint",
                                          help="Allow arbitrary pickled objects in CKPT (only for files you trust)."),
    adapt: Optional[int] = inference_options.adapt_option(),
    adapt_lr: Optional[float] = inference_options.adapt_lr_option(),
    refine_pose: Optional[inference_options.PoseRefinement] = inference_options.refine_option(),
    static_fraction: Optional[float] = inference_options.static_fraction_option(),
    static_rule: Optional[inference_options.StaticRule] = inference_options.static_rule_option(),
    refine_flow: Optional[int] = inference_options.refine_flow_option(),
) -> None:
    """Predict the flow of every point of PC1 (total, ego-motion and non-rigid parts) and the relative pose."""
    frame = frame.value
    if out.suffix.lower() not in SUFFIXES:
        fail(f"--out {out}: choose a .npz, .ply or .h5 file", code=2)
    if data is None and (pc1 is None or pc2 is None):
        fail("give PC1 and PC2, or --data FILE.h5", code=2)
    if data is not None and (pc1 is not None or out.suffix.lower() != ".h5" or frame != "hpl"):
        fail("--data predicts every pair of a pair file (HPL frame): give no PC1/PC2, no --frame, and an .h5 --out",
             code=2)
    adaptation, refinement, flow_refinement = inference_options.inference_settings(
        adapt, adapt_lr, refine_pose, static_fraction, static_rule, refine_flow)
    check_outputs([Output("--out", out)], [checkpoint, pc1, pc2, data])
    options = {"iters": iters, "seed": seed, "adapt": adaptation, "refine_pose": refinement,
               "refine_flow": flow_refinement}

    import torch

    check_precision_option(precision.value, torch.device(device).type)
    from egoflow.api import MIN_POINTS, load_model

    if points is not None and points < MIN_POINTS:
        raise typer.BadParameter(f"{points}: the model needs at least {MIN_POINTS} points per cloud",
                                 param_hint="'--points'")
    if data is not None:
        from egoflow.data_prep.store.reader import PairStore
        from egoflow.evaluation.loading import eval_dataset

        PairStore(data)  # the file is read before the model is loaded; its sampling needs the model's depth cut
        model = load_model(checkpoint, device=device, trust=trust_checkpoint, precision=precision.value)
        _predict_pair_file(model, eval_dataset([data], None, model.max_depth, seed=seed), data, out, points,
                           options)
        return
    from egoflow.data_prep.io.point_files import read_point_file
    from egoflow.data_prep.rigid import rotation_angle_and_translation
    from egoflow.api import as_points

    clouds = [as_points(read_point_file(path), str(path)) for path in (pc1, pc2)]  # before the model loads
    model = load_model(checkpoint, device=device, trust=trust_checkpoint, precision=precision.value)
    result = model.predict(*clouds, frame=frame, points=points, **options)
    write_prediction(out, clouds[0][result.indices], result, name=f"{model.source} {pc1.name} -> {pc2.name}",
                     pair_id=pc1.stem)
    speed = np.linalg.norm(result.flow, axis=1)
    console.print(f"{shown(out)}: flow of {len(result.flow)} of {len(clouds[0])} points of {shown(pc1)} "
                  f"(|flow| median {np.median(speed):.3f}, max {speed.max():.3f}), "
                  + ("pose after K={}: rotation {:.3f} deg, translation {:.3f}".format(
                      result.iters, *rotation_angle_and_translation(result.pose))
                     if result.decomposed else "total-flow model (no pose)")
                  + f"; frame {frame}", soft_wrap=True, highlight=False)


def _predict_pair_file(model, dataset, data: Path, out: Path, points, options: dict) -> None:
    def pairs():
        for sample in dataset:
            result = model.predict(sample["pc1"], sample["pc2"], points=points, **options)
            cloud = sample["pc1"].numpy()[result.indices]
            yield sample["pair_id"], cloud, result.flow, result.pose if result.decomposed else None

    write_prediction_pairs(f"{model.source} on {data}", pairs(), out)
    console.print(f"{shown(out)}: predictions for {len(dataset)} pairs of {shown(data)}", soft_wrap=True,
                  highlight=False)
