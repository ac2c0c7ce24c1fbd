"""Mixed precision (docs/DESIGN.md "Mixed precision"): the lattice layers, a training step and the predictions
under bf16-mixed against float32, the fast ops against the plain reference under bf16, and the precisions a
device cannot run refused up front."""

from __future__ import annotations

from typing import get_args

import lightning.pytorch  # noqa: F401  (binds its log handler to this process's stderr, not one CliRunner call's)
import pytest
import torch
import yaml
from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow.cli.choices import InferencePrecision, Precision
from egoflow.lattice.build import build_lattice
from egoflow.lattice.scales import ScaleSpec, ScaleTable
from egoflow.layers.bcl import DownBCL, UpBCL
from egoflow.layers.corr import CorrBCL
from egoflow.layers.lattice_ops import blur, use_naive_ops
from egoflow.precision import INFERENCE_PRECISIONS, PRECISIONS, autocast, precision_problem

pytestmark = pytest.mark.usefixtures("one_thread")
runner = CliRunner()
SHIPPED = "pretrained:ft-hybrid-tiny"

# bfloat16 keeps 8 significant bits (relative rounding 2^-9 = 0.2 %); a layer's outputs and gradients, sums of
# tens to hundreds of rounded products, land within 2 % of float32 (as a relative Frobenius norm), and so do the
# fast and the plain kernels of one layer, which round different intermediate tables.
LAYER_TOLERANCE = 2e-2
# Gradients: a pre-activation within bf16 rounding of zero takes the other LeakyReLU slope, and a handful of
# such kinks moves a bias gradient (a sum over every vertex) by a few per cent: within 10 %.
GRADIENT_TOLERANCE = 1e-1
# The non-rigid flow, a residual a sixth the size of the total flow, carries the same absolute error: within 10 %.
RESIDUAL_TOLERANCE = 1e-1
# float32 fast against float32 plain (tests/test_fast_ops.py checks float64 to 1e-10).
FLOAT32_TOLERANCE = 1e-5
# A training step's loss terms, bf16 against float32 (and fast against plain) on the same weights and inputs. The
# pose regressor starts at zero (the default), so both runs see the same lattices at every refinement step; a
# random regressor that moves the cloud by metres changes the rebuilt lattices and the terms by up to 2.5 %.
LOSS_TOLERANCE = 5e-3


def _lattice(device: str, points: int = 80, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    pc1 = torch.rand(2, points, 3, generator=gen) * 4
    pc2 = pc1 + 0.1 * torch.randn(2, points, 3, generator=gen)
    return build_lattice(pc1.to(device), pc2.to(device), ScaleTable((ScaleSpec(2.0, 1, 1, 1), ScaleSpec(1.0, 1, 1, 1))))


def _relative(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.linalg.vector_norm((a - b).double()) / torch.linalg.vector_norm(b.double()))


def _run(fn, inputs, module, precision: str, reference: bool, device: str):
    """``fn(*inputs)`` and the gradients of a fixed projection of it w.r.t. the inputs and ``module``'s weights."""
    leaves = [x.detach().clone().requires_grad_() for x in inputs]
    params = list(module.parameters()) if module is not None else []
    with use_naive_ops(reference), autocast(precision, torch.device(device).type):
        out = fn(*leaves)
    probe = torch.randn(out.shape, generator=torch.Generator().manual_seed(1)).to(device)
    grads = torch.autograd.grad((out.float() * probe).sum(), leaves + params, allow_unused=True)
    return out.detach().float(), [g for g in grads if g is not None]


def _compare(fn, inputs, device, module=None):
    runs = {(p, r): _run(fn, inputs, module, p, r, device) for p in ("32-true", "bf16-mixed") for r in (False, True)}
    for reference in (False, True):
        (out32, grads32), (out16, grads16) = runs["32-true", reference], runs["bf16-mixed", reference]
        # bf16 really ran (an op that skipped autocast would equal float32 to its last bits) ...
        assert _relative(out16, out32) > 1e-5
        # ... and stays near float32, forward and backward
        assert _relative(out16, out32) < LAYER_TOLERANCE
        assert len(grads16) == len(grads32)
        for g16, g32 in zip(grads16, grads32):
            assert torch.isfinite(g16).all() and g16.dtype == g32.dtype
            assert _relative(g16, g32) < GRADIENT_TOLERANCE
    for precision, tolerance, gradient_tolerance in (("32-true", FLOAT32_TOLERANCE, FLOAT32_TOLERANCE),
                                                     ("bf16-mixed", LAYER_TOLERANCE, GRADIENT_TOLERANCE)):
        (fast, fast_grads), (plain, plain_grads) = runs[precision, False], runs[precision, True]
        assert _relative(fast, plain) < tolerance
        for a, b in zip(fast_grads, plain_grads):
            assert _relative(a, b) < gradient_tolerance


def _skip_without_bf16(device: str) -> None:
    if precision_problem("bf16-mixed", torch.device(device).type):
        pytest.skip(f"{device} runs no bf16-mixed")


# ---------------------------------------------------------------- the layers, fast and plain, bf16 and float32

@pytest.mark.parametrize("method,channels", [("multiply_first", 8), ("by_tap", 64), ("dense", 8)])
def test_blur_under_bf16_is_near_float32_fast_and_plain(device, method, channels):
    _skip_without_bf16(device)
    cloud = _lattice(device)[0].pc1
    gen = torch.Generator().manual_seed(2)
    table = torch.randn(cloud.num_vertices, channels, generator=gen).to(device)
    weight = (torch.randn(cloud.blur_neighbors.shape[1], channels, 64, generator=gen) / 8).to(device)
    bias = torch.randn(64, generator=gen).to(device)
    _compare(lambda t, w, b: blur(t, cloud.blur_neighbors, w, b, method=method), (table, weight, bias), device)


def test_bcl_layers_under_bf16_are_near_float32_fast_and_plain(device):
    _skip_without_bf16(device)
    scale = _lattice(device)[0]
    torch.manual_seed(0)
    down, up = DownBCL(4, (8, 16)).to(device), UpBCL(16, (16, 8)).to(device)
    corr = CorrBCL(16, 0, (16, 16), (16, 8)).to(device)
    points = torch.randn(scale.pc1.num_points, 4, generator=torch.Generator().manual_seed(3)).to(device)
    _compare(lambda x: down(x, scale.pc1), (points,), device, down)

    vertices = torch.randn(scale.pc1.num_vertices, 16, generator=torch.Generator().manual_seed(4)).to(device)
    _compare(lambda t: up(t, scale.pc1), (vertices,), device, up)

    feat2 = torch.randn(scale.pc2.num_vertices, 16, generator=torch.Generator().manual_seed(5)).to(device)
    _compare(lambda a, b: corr(a, b, scale), (vertices, feat2), device, corr)


# ---------------------------------------------------------------- a training step, the model's outputs

def _batch(points: int = 256, seed: int = 0) -> dict:
    import math

    gen = torch.Generator().manual_seed(seed)
    pc1 = torch.rand(1, points, 3, generator=gen) * torch.tensor([10.0, 4.0, 20.0]) + torch.tensor([-5.0, -2.0, 5.0])
    a = math.radians(3.0)
    pose = torch.tensor([[math.cos(a), 0, math.sin(a), 0.2], [0, 1, 0, 0.0], [-math.sin(a), 0, math.cos(a), -0.5],
                         [0, 0, 0, 1]], dtype=torch.float32)[None]
    rigid = pc1 @ pose[0, :3, :3].T + pose[0, :3, 3] - pc1
    nonrigid = torch.zeros_like(pc1)
    nonrigid[:, :20] = 0.3
    return {"pc1": pc1, "pc2": pc1 + rigid + nonrigid, "flow": rigid + nonrigid, "flow_nonrigid": nonrigid,
            "pose": pose, "has_flow": torch.tensor([True]), "has_pose": torch.tensor([True]), "pair_id": ["0000000"]}


def _step(module, batch: dict, precision: str, reference: bool):
    module.zero_grad(set_to_none=True)
    torch.manual_seed(7)  # the same dropout masks in every run
    with use_naive_ops(reference), autocast(precision, "cpu"):
        terms = module.loss_terms(batch)
    terms["total"].backward()
    grads = {name: p.grad.clone() for name, p in module.named_parameters() if p.grad is not None}
    return {k: float(v.detach()) for k, v in terms.items()}, grads


def test_a_hybrid_training_step_under_bf16_is_near_float32_fast_and_plain():
    from egoflow.training.config import resolve_run_config
    from egoflow.training.module import EgoFlowModule

    config = resolve_run_config(model="tiny", train={"mode": "hybrid", "seed": 0}, model_overrides={"iters_train": 2})
    torch.manual_seed(0)
    module = EgoFlowModule(config).train()
    batch = _batch()
    runs = {(p, r): _step(module, batch, p, r) for p in ("32-true", "bf16-mixed") for r in (False, True)}
    for reference in (False, True):
        (terms32, grads32), (terms16, grads16) = runs["32-true", reference], runs["bf16-mixed", reference]
        assert set(terms16) == set(terms32) == {"epe3d", "nonrigid", "rigid", "nearest_neighbour",
                                                 "forward_backward", "total"}
        for name, value in terms16.items():
            assert abs(value - terms32[name]) <= LOSS_TOLERANCE * abs(terms32[name]), (name, value, terms32[name])
        assert terms16 != terms32  # autocast was on
        assert set(grads16) == set(grads32) and len(grads32) == len(list(module.parameters()))
        for name, g in grads16.items():
            assert g.dtype == torch.float32 and torch.isfinite(g).all(), name
        flat16 = torch.cat([g.flatten() for g in grads16.values()])
        flat32 = torch.cat([grads32[name].flatten() for name in grads16])
        assert torch.nn.functional.cosine_similarity(flat16, flat32, dim=0) > 0.999
    (fast, _), (plain, _) = runs["bf16-mixed", False], runs["bf16-mixed", True]
    for name, value in fast.items():
        assert abs(value - plain[name]) <= LOSS_TOLERANCE * abs(plain[name]), (name, value, plain[name])


def test_the_shipped_model_predicts_in_bf16_near_float32():
    from egoflow.api import load_model

    for seed in (1, 2):
        batch = _batch(points=600, seed=seed)
        clouds = batch["pc1"][0].numpy(), batch["pc2"][0].numpy()
        full = load_model(SHIPPED).predict(*clouds)
        half = load_model(SHIPPED, precision="bf16-mixed").predict(*clouds)
        for field, tolerance in (("flow", LAYER_TOLERANCE), ("ego_flow", LAYER_TOLERANCE),
                                 ("nonrigid_flow", RESIDUAL_TOLERANCE)):
            a, b = (torch.from_numpy(getattr(p, field)) for p in (half, full))
            assert a.dtype == b.dtype == torch.float32 and torch.isfinite(a).all()
            assert 0 < _relative(a, b) < tolerance, (field, _relative(a, b))
        assert abs(half.pose - full.pose).max() < 5e-3


# ---------------------------------------------------------------- precisions a device cannot run

def test_which_device_runs_which_precision(monkeypatch):
    assert precision_problem("bf16-mixed", "cpu") is None and precision_problem("32-true", "cpu") is None
    assert "CUDA" in precision_problem("16-mixed", "cpu")
    assert precision_problem("bf16-mixed", "mps") is not None
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: False)
    assert "bfloat16" in precision_problem("bf16-mixed", "cuda")
    assert precision_problem("16-mixed", "cuda") is None
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: True)
    assert precision_problem("bf16-mixed", "cuda") is None


def test_the_cli_precisions_are_the_configurations():
    from egoflow.training.config import TrainConfig

    assert {p.value for p in Precision} == set(PRECISIONS) == set(get_args(TrainConfig.model_fields["precision"].annotation))
    assert {p.value for p in InferencePrecision} == set(INFERENCE_PRECISIONS)


def _refused(result) -> str:
    assert "Traceback" not in result.output, result.output
    errors = [line for line in result.output.splitlines() if line.lower().startswith("error:")]
    assert len(errors) == 1, result.output
    return errors[0]


def test_a_precision_the_cpu_cannot_run_is_refused_before_any_work(write_pairs, tiny_checkpoint, tmp_path):
    data = write_pairs(tmp_path / "pairs.h5", pairs=2, points=300)
    ckpt = tiny_checkpoint(tmp_path / "tiny.ckpt")
    commands = {
        "fit": ["fit", "--data", str(data), "--model", "tiny", "--max-steps", "1", "--precision", "16-mixed",
                "--accelerator", "cpu", "--out", str(tmp_path / "run")],
        "check-learning": ["check-learning", "--data", str(data), "--precision", "16-mixed",
                           "--out", str(tmp_path / "check")],
        "test": ["test", str(ckpt), "--data", str(data), "--precision", "16-mixed", "--out", str(tmp_path / "t")],
        "predict": ["predict", str(ckpt), "--data", str(data), "--precision", "16-mixed",
                    "--out", str(tmp_path / "p.h5")],
        "demo": ["demo", "--precision", "16-mixed", "--out", str(tmp_path / "demo")],
    }
    for name, args in commands.items():
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (name, result.output)
        line = _refused(result)
        assert "'--precision'" in line and "16-mixed" in line and "CUDA" in line, (name, line)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pairs.h5", "tiny.ckpt"]  # nothing written
    result = runner.invoke(app, ["fit", "--data", str(data), "--precision", "bf16-true", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "'--precision'" in _refused(result)


def test_a_config_precision_the_cpu_cannot_run_names_the_config(write_pairs, tmp_path):
    data = write_pairs(tmp_path / "pairs.h5", pairs=2, points=300)
    config = tmp_path / "half.yaml"
    config.write_text(yaml.safe_dump({"train": {"precision": "16-mixed"}}))
    result = runner.invoke(app, ["fit", "--config", str(config), "--data", str(data), "--model", "tiny",
                                 "--accelerator", "cpu", "--out", str(tmp_path / "run")])
    assert result.exit_code == 1
    line = _refused(result)
    assert str(config) in line and "train.precision" in line and "CUDA" in line
    assert not (tmp_path / "run").exists()


def test_egoflow_test_in_bf16_scores_near_float32(write_pairs, tmp_path):
    import json

    data = write_pairs(tmp_path / "pairs.h5", pairs=2, points=600)
    means = {}
    for precision in ("32-true", "bf16-mixed"):
        out = tmp_path / precision
        result = runner.invoke(app, ["test", SHIPPED, "--data", str(data), "--points", "500", "--precision",
                                     precision, "--out", str(out)])
        assert result.exit_code == 0, result.output
        report = json.loads((out / "metrics.json").read_text())
        assert report["precision"] == precision
        means[precision] = report["metrics"]
    for metric in ("EPE3D", "ROE", "RLE"):
        full, half = means["32-true"][metric], means["bf16-mixed"][metric]
        assert half != full and abs(half - full) <= LAYER_TOLERANCE * full, (metric, half, full)


def test_as_dtype_makes_no_call_for_a_tensor_of_that_type():
    from egoflow.layers.fast.operators import as_dtype

    x = torch.randn(4, 3)
    assert as_dtype(x, torch.float32) is x  # no ATen call: the lattice ops make thousands a step
    y = as_dtype(x, torch.bfloat16)
    assert y.dtype == torch.bfloat16 and torch.equal(y, x.to(torch.bfloat16))
