"""Harness predictors (egoflow.evaluation.harness): a checkpoint's network, with `egoflow test`'s inference
options around it, and the baselines."""

from __future__ import annotations

import dataclasses
from typing import Optional

from egoflow.baselines import ICPConfig, icp_flow, zero_flow
from egoflow.flow_refinement import flow_refined_predictor
from egoflow.nsfp import nsfp_flow, settings_for
from egoflow.pose_refinement import refined_predictor
from egoflow.precision import autocast
from egoflow.evaluation.loading import LoadedNetwork
from egoflow.test_time import adapted_predictor


def network_predictor(loaded: LoadedNetwork, iters: Optional[int], precision: str = "32-true"):
    """A harness predictor of a checkpoint's network at K = ``iters`` (None: the model's own K).
    ``precision``: one of egoflow.precision.INFERENCE_PRECISIONS (a ``-mixed`` one runs the model under
    autocast; its outputs are float32 either way)."""
    network, decomposed = loaded.network, loaded.decomposed

    def predict(pc1, pc2):
        with autocast(precision, pc1.device.type):
            out = network(pc1, pc2, iters=iters)
        if not decomposed:
            return out.flow, None
        return out.flow, out.pose, out.iteration_poses
    return predict


def inference_predictor(loaded: LoadedNetwork, iters: Optional[int], opts):
    """The network's predictor with the inference options of ``opts`` (egoflow.evaluation.suite.TestOptions):
    adaptation on each pair, then ICP on the (adapted) prediction, then the flow refinement. All run inside
    the predictor, so the harness's time per pair includes them."""
    predictor = network_predictor(loaded, iters, opts.precision) if opts.adapt is None else \
        adapted_predictor(loaded.network, dataclasses.replace(opts.adapt, iters=iters), loaded.decomposed,
                          opts.precision)
    if opts.refine_pose is not None:
        predictor = refined_predictor(predictor, opts.refine_pose)
    return predictor if opts.refine_flow is None else flow_refined_predictor(predictor, opts.refine_flow)


def inference_label(opts) -> str:
    """What the run's name adds for its inference options, e.g. ", adapt 10 (lr 0.0003, per pair), icp keep
    q=0.3, refine flow 150" (a baseline's run has only the flow refinement)."""
    parts = []
    if opts.adapt is not None:
        parts.append(f"adapt {opts.adapt.steps} (lr {opts.adapt.lr:g}, per pair)")
    if opts.refine_pose is not None:
        rule = ", nearer" if opts.refine_pose.static_rule == "nearer" else ""
        parts.append(f"icp {opts.refine_pose.residual} q={opts.refine_pose.static_fraction:g}{rule}")
    if opts.refine_flow is not None:
        parts.append(f"refine flow {opts.refine_flow.steps}")
    return "".join(", " + p for p in parts)


NSFP_BASELINES = ("nsfp", "nsfp-fast")


def baseline_predictor(name: str, seed: int = 0, icp: ICPConfig = ICPConfig()):
    """``seed``: NSFP's initial weights (the same for every pair, so a pair's flow does not depend on its place);
    ``icp``: the ICP baseline's settings."""
    if name in NSFP_BASELINES:
        settings = settings_for(name, seed)
        return lambda pc1, pc2: (nsfp_flow(pc1, pc2, settings), None)
    fn = {"icp": lambda pc1, pc2: icp_flow(pc1, pc2, icp), "zero": zero_flow}[name]

    def predict(pc1, pc2):
        out = fn(pc1, pc2)
        return out.flow, out.pose
    return predict


def baseline_source(name: str, seed: int, icp: ICPConfig) -> dict:
    if name in NSFP_BASELINES:
        return {"baseline": name, "baseline_settings": dataclasses.asdict(settings_for(name, seed))}
    if name == "icp":
        return {"baseline": name, "baseline_settings": dataclasses.asdict(icp)}
    return {"baseline": name}
