"""Harness predictors (egoflow.evaluation.harness): a checkpoint's network, with `egoflow test`'s inference
options around it, and the baselines."""

from __future__ import annotations

import dataclasses
from typing import Optional

from egoflow.baselines import ICPConfig, icp_flow, zero_flow
from egoflow.flow_refinement import FlowRefinementSettings, flow_refined_predictor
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
    return _with_flow_refinement(predictor, opts.refine_flow)


def _with_flow_refinement(predictor, settings: Optional[FlowRefinementSettings]):
    return predictor if settings is None else flow_refined_predictor(predictor, settings)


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


def baseline_predictor(name: str, seed: int = 0, icp: ICPConfig = ICPConfig(),
                       refine_flow: Optional[FlowRefinementSettings] = None):
    """``seed``: NSFP's initial weights (the same for every pair, so a pair's flow does not depend on its place);
    ``icp``: the ICP baseline's settings; ``refine_flow``: the flow refinement after the baseline, if any."""
    if name in NSFP_BASELINES:
        settings = settings_for(name, seed)
        return _with_flow_refinement(lambda pc1, pc2: (nsfp_flow(pc1, pc2, settings), None), refine_flow)
    fn = {"icp": lambda pc1, pc2: icp_flow(pc1, pc2, icp), "zero": zero_flow}[name]

    def predict(pc1, pc2):
        out = fn(pc1, pc2)
        return out.flow, out.pose
    return _with_flow_refinement(predict, refine_flow)


def baseline_source(name: str, seed: int, icp: ICPConfig,
                    refine_flow: Optional[FlowRefinementSettings] = None) -> dict:
    """What ``metrics.json`` records of a baseline run: the baseline, its settings, and any flow refinement."""
    source = {"baseline": name}
    if name in NSFP_BASELINES:
        source["baseline_settings"] = dataclasses.asdict(settings_for(name, seed))
    elif name == "icp":
        source["baseline_settings"] = dataclasses.asdict(icp)
    if refine_flow is not None:
        source["flow_refinement"] = refine_flow.as_dict()
    return source
