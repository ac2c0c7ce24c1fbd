"""The inference options `egoflow test` and `egoflow predict` share: test-time self-supervision (--adapt), the
ICP-refined ego-motion (--refine-pose) and the per-pair flow refinement (--refine-flow); their defaults live in
egoflow (docs/guide/evaluation.md). The commands annotate the options with this module's ``PoseRefinement``
and ``StaticRule``."""

from __future__ import annotations

from typing import Optional

import typer

from egoflow.cli.choices import PoseRefinement, StaticRule

ADAPT_HELP = ("Test-time self-supervision: fine-tune a copy of the model for STEPS Adam steps on each pair with "
              "the self-supervised losses only (L_nn + L_fb; no ground truth), weights reset for every pair.")
ADAPT_LR_HELP = "Learning rate of --adapt (default: the one chosen on synthetic pairs, 3e-4)."
REFINE_HELP = ("Refine the predicted ego-motion with ICP started from it, on the points judged static (the "
               "--static-fraction with the smallest predicted non-rigid flow); those take the refined rigid "
               "flow. icp: the other points keep the model's flow; icp-recompute: they get the refined rigid "
               "flow plus the model's non-rigid flow.")
STATIC_HELP = "Share of points --refine-pose judges static (default: chosen on synthetic pairs, 0.3)."
STATIC_RULE_HELP = ("Which points --refine-pose judges static: residual, the --static-fraction with the smallest "
                    "predicted non-rigid flow; nearer, also every other point the refined rigid flow carries "
                    "nearer to pc2 than its own flow does.")

REFINE_FLOW_HELP = ("Last, optimise every point's flow{whose} for STEPS Adam steps on the pair alone: moved points "
                    "onto pc2's nearest points, neighbours moving together (after SCOOP's refinement; no ground "
                    "truth; settings chosen on synthetic pairs).")


def _positive(value: Optional[float]) -> Optional[float]:
    if value is not None and not value > 0:
        raise typer.BadParameter(f"{value}: expected a number > 0")
    return value


def _share(value: Optional[float]) -> Optional[float]:
    if value is not None and not 0 < value <= 1:
        raise typer.BadParameter(f"{value}: expected a share in (0, 1]")
    return value


def adapt_option():
    return typer.Option(None, "--adapt", min=1, metavar="STEPS", help=ADAPT_HELP)


def adapt_lr_option():
    return typer.Option(None, "--adapt-lr", callback=_positive, help=ADAPT_LR_HELP)


def refine_option():
    return typer.Option(None, "--refine-pose", help=REFINE_HELP)


def static_fraction_option():
    return typer.Option(None, "--static-fraction", callback=_share, help=STATIC_HELP)


def static_rule_option():
    return typer.Option(None, "--static-rule", help=STATIC_RULE_HELP)


def refine_flow_option(baselines: bool = False):
    """``baselines``: the command also refines a --baseline's flow."""
    whose = " (a model's or a --baseline's)" if baselines else ""
    return typer.Option(None, "--refine-flow", min=1, max=100_000, metavar="STEPS",
                        help=REFINE_FLOW_HELP.format(whose=whose))


def inference_settings(adapt: Optional[int], adapt_lr: Optional[float], refine: Optional[PoseRefinement],
                       static_fraction: Optional[float], static_rule: Optional[StaticRule] = None,
                       refine_flow: Optional[int] = None):
    """(AdaptationSettings or None, PoseRefinementSettings or None, FlowRefinementSettings or None); a tuning
    option without its option is refused (exit 2)."""
    if adapt is None and adapt_lr is not None:
        raise typer.BadParameter("needs --adapt STEPS", param_hint="'--adapt-lr'")
    if refine is None and static_fraction is not None:
        raise typer.BadParameter("needs --refine-pose", param_hint="'--static-fraction'")
    if refine is None and static_rule is not None:
        raise typer.BadParameter("needs --refine-pose", param_hint="'--static-rule'")
    adaptation = refinement = flow_refinement = None
    if adapt is not None:
        from egoflow.test_time import DEFAULT_LR, AdaptationSettings

        adaptation = AdaptationSettings(steps=adapt, lr=DEFAULT_LR if adapt_lr is None else adapt_lr)
    if refine is not None:
        from egoflow.pose_refinement import PoseRefinementSettings

        defaults = PoseRefinementSettings()
        refinement = PoseRefinementSettings(
            static_fraction=defaults.static_fraction if static_fraction is None else static_fraction,
            residual="recompute" if refine is PoseRefinement.icp_recompute else "keep",
            static_rule=defaults.static_rule if static_rule is None else static_rule.value)
    if refine_flow is not None:
        from egoflow.flow_refinement import FlowRefinementSettings

        flow_refinement = FlowRefinementSettings(steps=refine_flow)
    return adaptation, refinement, flow_refinement
