"""`egoflow test`: a checkpoint at one or several K, or a baseline, in one harness; files and pictures."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional, Sequence

import numpy as np
import torch

from egoflow.data_prep.io.files import write_atomic
from egoflow.baselines import ICPConfig
from egoflow.precision import autocast, check_precision
from egoflow.flow_refinement import FlowRefinementSettings
from egoflow.pose_refinement import PoseRefinementError, PoseRefinementSettings
from egoflow.prediction_files import write_predictions
from egoflow.evaluation.harness import EvaluationResult, evaluate, plot_error_histogram, plot_qualitative, write_result
from egoflow.evaluation.loading import LoadedNetwork, eval_dataset, load_network
from egoflow.evaluation.predictors import baseline_predictor, baseline_source, inference_label, inference_predictor
from egoflow.evaluation.step_diagnostics import plot_residual_vs_step, refinement_check
from egoflow.data.config import evaluation_max_depth
from egoflow.test_time import AdaptationSettings


@dataclass
class TestOptions:
    """The protocol's points and seed are given (the command line's defaults are the run schema's
    ``data.eval_num_points`` and ``data.eval_seed``); its depth cut is the checkpoint's
    (:func:`egoflow.data.config.evaluation_max_depth`)."""

    data: Sequence[Path]
    out: Path
    points: Optional[int]               # per cloud, pc1 and pc2 drawn independently; None: every point
    seed: int                           # seed of the evaluation sampling: a rerun scores the same points
    device: str = "cpu"
    limit: Optional[int] = None         # evaluate only the first pairs
    renders: int = 2                    # qualitative pictures of the first pairs
    save_predictions: bool = False      # predictions.h5 beside metrics.json
    refinement_check: bool = False      # one step on aligned / ±0.3 m offset pairs (egoflow.evaluation.step_diagnostics)
    check_pairs: int = 20               # pairs the refinement check uses
    trust_checkpoint: bool = False      # allow arbitrary unpickling of the checkpoint (egoflow.checkpoint_io)
    precision: str = "32-true"          # the model's float32 weights, with autocast for the -mixed ones
    adapt: Optional[AdaptationSettings] = None            # test-time self-supervision (egoflow.test_time)
    refine_pose: Optional[PoseRefinementSettings] = None  # ICP from the predicted pose (egoflow.pose_refinement)
    refine_flow: Optional[FlowRefinementSettings] = None  # per-point flow optimisation (egoflow.flow_refinement)
    icp: ICPConfig = ICPConfig()        # the settings of ``--baseline icp``


def _one_step_of(loaded: LoadedNetwork, precision: str):
    def step(pc1, pc2):
        with autocast(precision, pc1.device.type):
            return loaded.network(pc1, pc2, iters=1).iteration_poses[0]
    return step


def run_tests(opts: TestOptions, checkpoint: Optional[Path] = None, iters: Sequence[Optional[int]] = (None,),
              baseline: Optional[str] = None, repeats: int = 1) -> list[EvaluationResult]:
    """Evaluate, write ``metrics.json`` / ``per_pair.csv`` per run and the EPE3D histogram; return the results.

    ``repeats`` R > 1 scores every run on R independent draws of the points, with the sampling seeds
    ``opts.seed``, ``opts.seed + 1``, ...: each draw is written as a run of its own into ``seedS/`` of the
    run's folder, and the run's folder holds their aggregate (:func:`over_seeds`)."""
    if repeats < 1:
        raise ValueError(f"repeats={repeats}: expected 1 or more")
    check_precision(opts.precision, torch.device(opts.device).type)
    runs = []  # (name, predictor of a seed, output folder, K or None)
    if baseline is not None:
        runs.append((baseline + inference_label(opts),
                     lambda seed: baseline_predictor(baseline, seed, opts.icp, opts.refine_flow), opts.out, None))
        source_of = lambda seed: baseline_source(baseline, seed, opts.icp, opts.refine_flow)  # noqa: E731
        max_depth = evaluation_max_depth(None)
    else:
        loaded = load_network(checkpoint, map_location=opts.device, trust=opts.trust_checkpoint)
        max_depth = evaluation_max_depth(loaded.stored, f"{checkpoint}: stored config")
        default_k = loaded.iters_eval
        if opts.refine_pose is not None and not loaded.decomposed:
            raise PoseRefinementError(f"{checkpoint}: a total-flow model predicts no ego-motion for "
                                      "--refine-pose to refine")
        for k in iters:
            name = f"K={k if k is not None else default_k}" if loaded.decomposed else "total"
            sub = opts.out if len(iters) == 1 else opts.out / name.replace("=", "")
            # a predictor of its own for each draw, as a separate run of that seed has
            runs.append((name + inference_label(opts), lambda seed, k=k: inference_predictor(loaded, k, opts), sub,
                         k if k is not None else default_k))
        source = {"checkpoint": str(checkpoint), "model": loaded.model["name"], "variant": loaded.model["variant"],
                  "precision": opts.precision,
                  "adaptation": None if opts.adapt is None else opts.adapt.as_dict(),
                  "pose_refinement": None if opts.refine_pose is None else opts.refine_pose.as_dict(),
                  "flow_refinement": None if opts.refine_flow is None else opts.refine_flow.as_dict()}
        source_of = lambda seed: source  # noqa: E731
    seeds = [opts.seed + i for i in range(repeats)]
    draws, first = [], None  # draws[i][j]: run j on seed i
    for seed in seeds:
        dataset = eval_dataset(opts.data, opts.points, max_depth, seed=seed, limit=opts.limit)
        first = dataset if first is None else first
        draws.append([evaluate(name, predictor(seed), dataset, device=opts.device, total=len(dataset),
                               keep=None if opts.save_predictions else opts.renders)
                      for name, predictor, _, _ in runs])
    results = draws[0] if repeats == 1 else [over_seeds([d[j] for d in draws], seeds) for j in range(len(runs))]
    check = None
    if opts.refinement_check and baseline is None and loaded.decomposed:
        check = refinement_check(_one_step_of(loaded, opts.precision), itertools.islice(first, opts.check_pairs),
                                 device=opts.device)
    # Every file is written into a staging folder beside the earlier evaluation's, then the two are
    # swapped as a set: --out never mixes the outputs of two evaluations.
    with staged_entries(opts.out) as stage:
        for j, (name, _, out_dir, k) in enumerate(runs):
            out_dir = stage / out_dir.relative_to(opts.out)
            for seed, draw in zip(seeds, draws):
                _write_draw(draw[j], out_dir if repeats == 1 else out_dir / f"seed{seed}", opts,
                            {**source_of(seed), **_protocol(opts, seed, max_depth), "iters": k})
            if repeats > 1:
                write_result(results[j], out_dir, extra={**source_of(opts.seed),
                                                         **_protocol(opts, opts.seed, max_depth),
                                                         "repeats": repeats, "iters": k})
        plot_error_histogram(results, stage / "epe3d_histogram.png")
        steps = {r.name: r.steps for r in results if r.steps}
        if steps:
            plot_residual_vs_step(steps, stage / "residual_vs_step.png")
        if check is not None:
            write_atomic(stage / "refinement_check.json", json.dumps({**source_of(opts.seed),
                                                                     **_protocol(opts, opts.seed, max_depth), **check},
                                                                    indent=2).encode())
    return results


def _protocol(opts: TestOptions, seed: int, max_depth: float) -> dict:
    """The protocol travels with the numbers: a rerun with these settings scores the same points."""
    return {"data": [str(p) for p in opts.data], "points": "all" if opts.points is None else opts.points,
            "seed": seed, "max_depth": max_depth, "limit": opts.limit,
            "sampling": "pc1 and pc2 drawn independently" if opts.points is not None else "every point"}


def _write_draw(result: EvaluationResult, out_dir: Path, opts: TestOptions, extra: dict) -> None:
    """One evaluation's files: predictions, ``metrics.json``, ``per_pair.csv`` and its renders."""
    if opts.save_predictions:
        write_predictions(result, out_dir / "predictions.h5")
    write_result(result, out_dir, extra=extra)
    for pair_id, p in list(result.predictions.items())[:opts.renders]:  # the evaluated flows, not a rerun
        plot_qualitative(torch.from_numpy(p.pc1), torch.from_numpy(p.flow), torch.from_numpy(p.flow_gt),
                         out_dir / f"render_{pair_id}.png", title=f"{result.name}: pair {pair_id}")


def over_seeds(draws: Sequence[EvaluationResult], seeds: Sequence[int]) -> EvaluationResult:
    """One run scored on several draws of the points (``draws[i]`` with sampling seed ``seeds[i]``): each
    metric's mean over the draws that have it, its spread (sample standard deviation, min and max), the
    draws' own figures, every per-pair row tagged with its seed, and all point errors."""
    means, spread = {}, {}
    for key in dict.fromkeys(k for d in draws for k in d.means):
        values = np.array([d.means[key] for d in draws if key in d.means])
        means[key] = float(values.mean())
        spread[key] = {"std": float(values.std(ddof=1)) if len(values) > 1 else 0.0,
                       "min": float(values.min()), "max": float(values.max()), "draws": len(values)}
    rows = [{"seed": seed, **row} for seed, d in zip(seeds, draws) for row in d.per_pair]
    per_seed = [{"seed": seed, "metrics": d.means, "seconds_per_pair": d.seconds_per_pair}
                for seed, d in zip(seeds, draws)]
    steps = [{key: row[key] if key == "step" else float(np.mean([d.steps[i][key] for d in draws])) for key in row}
             for i, row in enumerate(draws[0].steps)] if all(d.steps for d in draws) else []
    return EvaluationResult(draws[0].name, means, rows, np.concatenate([d.point_errors for d in draws]),
                            float(np.mean([d.seconds_per_pair for d in draws])), {}, steps,
                            spread=spread, seeds=per_seed)


# What one evaluation writes into --out (K1/, K5/ ... with several --iters): the next evaluation replaces
# all of them as a set; any other file in the folder is kept.
OUTPUT_ENTRIES = ("metrics.json", "per_pair.csv", "point_errors.npy", "predictions.h5", "refinement_check.json",
                  "epe3d_histogram.png", "residual_vs_step.png", "render_*.png", "K[0-9]*", "total", "seed[0-9]*")


@contextmanager
def staged_entries(out: Path) -> Iterator[Path]:
    """A staging folder inside ``out``; when the block succeeds, the :data:`OUTPUT_ENTRIES` in ``out`` are
    replaced by the staged ones. A failure before or during the swap leaves ``out`` as it was (a folder
    this call created is removed again)."""
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".egoflow-test-new-", dir=out))
    old = Path(tempfile.mkdtemp(prefix=".egoflow-test-old-", dir=out))
    set_aside, placed = [], []
    try:
        yield stage
        for entry in sorted({p.name for pattern in OUTPUT_ENTRIES for p in out.glob(pattern)}):
            os.replace(out / entry, old / entry)
            set_aside.append(entry)
        for entry in sorted(p.name for p in stage.iterdir()):
            os.replace(stage / entry, out / entry)
            placed.append(entry)
    except BaseException:
        for entry in placed:
            _remove(out / entry)
        for entry in set_aside:
            os.replace(old / entry, out / entry)
        shutil.rmtree(stage, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    shutil.rmtree(stage)
    shutil.rmtree(old)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink()
