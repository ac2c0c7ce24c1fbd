"""The fixed choices of the command line as Enums, so that Typer lists them in --help and refuses others.

Plain string values (no torch, no pydantic here): the commands pass ``.value`` on to the typed
configuration, which names the same choices (tests/test_cli.py checks that they agree).
"""

from __future__ import annotations

from enum import Enum


class Mode(str, Enum):
    """Training supervision (paper §3.3): ground truth, ground truth + self-supervised, self-supervised."""
    full = "full"
    hybrid = "hybrid"
    self = "self"


class Variant(str, Enum):
    """``total``: HPLFlowNet alone; ``decomposed``: ego-motion + non-rigid residual."""
    total = "total"
    decomposed = "decomposed"


class Baseline(str, Enum):
    """Non-learned methods: point-to-point ICP, zero flow, Neural Scene Flow Prior (paper settings, or bounded)."""
    icp = "icp"
    zero = "zero"
    nsfp = "nsfp"
    nsfp_fast = "nsfp-fast"


class RawFormat(str, Enum):
    flyingthings = "flyingthings"
    kitti = "kitti"


class Scenes(str, Enum):
    street = "street"
    flyingthings = "flyingthings"


class Size(str, Enum):
    small = "small"
    full = "full"


class SplitChoice(str, Enum):
    train = "train"
    val = "val"
    all = "all"


class Pairing(str, Enum):
    exact = "exact"
    paper = "paper"


class Frame(str, Enum):
    """Axes of a user's clouds: hpl (x left, y up, z forward), opencv (x right, y down, z forward), lidar (x
    forward, y left, z up); egoflow.api.FRAMES names the same (tests/test_predict.py)."""
    hpl = "hpl"
    opencv = "opencv"
    lidar = "lidar"


class Precision(str, Enum):
    """``fit``'s numeric precisions (Lightning's names); egoflow.precision.PRECISIONS names the same."""
    double = "64-true"
    single = "32-true"
    bf16_mixed = "bf16-mixed"
    fp16_mixed = "16-mixed"


class InferencePrecision(str, Enum):
    """``test`` / ``predict``: float32, or float32 weights under autocast (egoflow.precision.INFERENCE_PRECISIONS)."""
    single = "32-true"
    bf16_mixed = "bf16-mixed"
    fp16_mixed = "16-mixed"


def value(choice: Enum | None) -> str | None:
    """The plain string of an optional choice."""
    return None if choice is None else choice.value


class PoseRefinement(str, Enum):
    """Refine the predicted ego-motion with ICP on the points judged static (docs/guide/evaluation.md):
    ``icp`` keeps the model's flow on the other points, ``icp-recompute`` gives them the refined rigid flow
    plus the model's non-rigid flow."""
    icp = "icp"
    icp_recompute = "icp-recompute"


class StaticRule(str, Enum):
    """Which points --refine-pose judges static (docs/guide/evaluation.md): ``residual`` the share with the
    smallest predicted non-rigid flow; ``nearer`` also every point the refined rigid flow carries nearer pc2."""
    residual = "residual"
    nearer = "nearer"
