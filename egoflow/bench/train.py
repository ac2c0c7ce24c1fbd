"""`egoflow bench train`: one optimiser step (forward, both losses' passes, backward, Adam) of the
training module, fast lattice ops against the plain (naive) ops measured in the same run.

Rows: tiny 4 x 512 hybrid K = 5, small 4 x 2048 hybrid K = 5, paper widths 1 x 8192 full
K = 1; ``quick`` runs tiny 2 x 128 hybrid K = 2 only (a smoke run). Input: FlyingThings3D-like
synthetic pairs (``egoflow prep synthetic --scenes flyingthings``, seed 7), sampled as training
samples (``PairDataset``), float32, training mode (dropout on, the same masks for both paths).
The baseline is the same step under :func:`egoflow.layers.lattice_ops.use_naive_ops` (the naive kernels) on a
model whose config asks for sorted lattice tables (``lattice_tables: sorted``, the other devices' path); the
`egoflow test` rows' plain path builds its lattices as the checkpoint's config says.
A third step, the fast one under ``bf16-mixed`` autocast (:mod:`egoflow.precision`), runs in the same
process and is set against the float32 fast step.

Both implementations run in one fresh process, alternating step by step, so a change of the
machine's load hits both alike; the medians of the timed steps are compared. Every process treats
malloc as the CLI does (:mod:`egoflow.allocator`, off unless ``EGOFLOW_CPU_ALLOCATOR=keep``); a row per
case measures what kept freed memory gives: the fast step in fresh processes with and without it,
alternating. The matmul share is
the self time of the matrix products (dense ``mm`` / ``addmm`` / ``bmm`` and, on the fast path, the
CSR products, which are ``addmm`` too) in ``torch.profiler`` over one more step. The dense matmul FLOPs
of a step (forward and backward; the CSR products left out, they are memory-bound gathers) are counted
from the shapes of every dense ``mm`` / ``addmm`` / ``bmm`` it dispatches: that count at the machine
marker's float32 or bf16 matmul rate is the step's floor. Peak memory is measured for each path in its
own fresh process, on its first step (what a new run pays).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import torch

from egoflow.allocator import keep_freed_memory_if_asked
from egoflow.bench.peak_memory import PeakMemory, in_fresh_process
from egoflow.bench.rows import BenchRow
from egoflow.bench.timing import median_time

SEED = 7  # the pairs of `egoflow prep synthetic --scenes flyingthings --seed 7`
CASES = (  # (preset, batch, points, mode, K)
    ("tiny", 4, 512, "hybrid", 5),
    ("small", 4, 2048, "hybrid", 5),
    ("paper", 1, 8192, "full", 1),
)
QUICK_CASES = (("tiny", 2, 128, "hybrid", 2),)
EVAL_CHECKPOINT = "pretrained:ft-hybrid-tiny"
EVAL_PAIRS, EVAL_POINTS = 10, 8192   # `egoflow test` defaults: 8192 points per cloud
QUICK_EVAL = (2, 1024)
MATMUL_OPS = {"aten::mm", "aten::addmm", "aten::addmm_", "aten::bmm", "aten::baddbmm", "aten::matmul",
              "aten::_sparse_csr_mm", "aten::_sparse_mm"}
IMPLEMENTATIONS = ("fast", "reference")
STEPS = (*IMPLEMENTATIONS, "bf16")  # bf16: the fast step under bf16-mixed autocast (the fast ops)
LATTICE_TABLES = {"fast": "auto", "reference": "sorted", "bf16": "auto"}  # the model config's, per step
ALLOCATOR_SETTINGS = ("keep", "default")


def training_batch(batch: int, points: int, device: str) -> dict:
    """``batch`` FlyingThings3D-like pairs, ``points`` points each, as the training loader gives them."""
    from egoflow.data_prep.synthetic.pairs import write_synthetic_pairs
    from egoflow.data.dataset import PairDataset, collate_pairs, evaluation_sampling
    from egoflow.data.config import DataConfig

    data = DataConfig()
    with tempfile.TemporaryDirectory() as tmp:
        write_synthetic_pairs(Path(tmp), pairs=batch, seed=SEED, scenes="flyingthings", val_fraction=0.0)
        sampling = evaluation_sampling(points, data.max_depth, data.eval_seed)  # fixed draws: the same batch per case
        dataset = PairDataset([Path(tmp) / "train.h5"], sampling, train=False)
        samples = collate_pairs([dataset[i] for i in range(batch)])
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in samples.items()}


def training_module(case: tuple, device: str, lattice_tables: str = "auto"):
    """The case's training module (seed 0), in training mode; ``lattice_tables``: the model config's."""
    from egoflow.training.config import resolve_run_config
    from egoflow.training.module import EgoFlowModule

    preset, batch, _, mode, k = case
    torch.manual_seed(0)
    config = resolve_run_config(model=preset, train={"mode": mode, "batch_size": batch, "seed": 0},
                                model_overrides={"iters_train": k, "iters_eval": k, "lattice_tables": lattice_tables})
    module = EgoFlowModule(config).to(device)
    module.train()
    return module


def training_step(case: tuple, device: str, batch_data: dict, lattice_tables: str = "auto"):
    """A training module of the case and its step (seeded per call, so dropout draws the same masks);
    ``lattice_tables``: the model config's."""
    module = training_module(case, device, lattice_tables)
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-4)
    calls = [0]

    def step() -> float:
        torch.manual_seed(calls[0])
        calls[0] += 1
        optimizer.zero_grad(set_to_none=True)
        total = module.loss_terms(batch_data)["total"]
        total.backward()
        optimizer.step()
        return float(total.detach())
    return step


def _in_mode(implementation: str, step, device: str = "cpu"):
    from egoflow.layers.lattice_ops import use_naive_ops
    from egoflow.precision import autocast

    precision = "bf16-mixed" if implementation == "bf16" else "32-true"

    def run():
        with use_naive_ops(implementation == "reference"), autocast(precision, torch.device(device).type):
            return step()
    return run


class _DenseMatmulFlops(torch.utils._python_dispatch.TorchDispatchMode):
    """Counts ``2·m·k·n`` for every dense (strided) matrix product dispatched inside it, backward included."""

    _OPS = {torch.ops.aten.mm: 0, torch.ops.aten.bmm: 0, torch.ops.aten.addmm: 1, torch.ops.aten.addmm_: 1,
            torch.ops.aten.baddbmm: 1}  # -> position of the first factor

    def __init__(self):
        super().__init__()
        self.flops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        first = self._OPS.get(func._overloadpacket)
        if first is not None:
            a, b = args[first], args[first + 1]
            if a.layout == torch.strided and b.layout == torch.strided:
                self.flops += 2 * a.numel() * b.shape[-1]
        return func(*args, **(kwargs or {}))


def dense_matmul_flops(step) -> int:
    """The dense matmul FLOPs of one call of ``step``."""
    with _DenseMatmulFlops() as counter:
        step()
    return counter.flops


def matmul_share(step, device: str) -> float:
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    return sum(e.self_cpu_time_total for e in events if e.key in MATMUL_OPS) / max(total, 1e-9)


def _compare(case: tuple, device: str, repeats: int) -> dict:
    """In this (fresh) process: both paths alternating, median step of each, losses, matmul shares."""
    keep_freed_memory_if_asked()
    data = training_batch(case[1], case[2], device)
    steps = {name: _in_mode(name, training_step(case, device, data, LATTICE_TABLES[name]), device) for name in STEPS}
    losses = {name: step() for name, step in steps.items()}  # the warm-up steps: same seed, same batch
    walls = {name: [] for name in STEPS}
    cpus = {name: [] for name in STEPS}
    for _ in range(max(repeats, 1)):
        for name, step in steps.items():
            # The loss of the last timed step: after a few Adam steps on each path (the first step's
            # loss is the same forward, whose small differences float32 rounds away).
            timing = median_time(lambda: losses.__setitem__(name, step()), 1, device, warmup=False)
            walls[name].append(timing.wall_s)
            cpus[name].append(timing.cpu_s)
    shares = {name: matmul_share(step, device) for name, step in steps.items()}
    flops = {name: dense_matmul_flops(step) for name, step in steps.items()}
    median = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
    return {"wall": {n: median(v) for n, v in walls.items()}, "cpu": {n: median(v) for n, v in cpus.items()},
            "loss": losses, "matmul": shares, "flops": flops}


def _first_step_peak(case: tuple, device: str, implementation: str) -> float:
    keep_freed_memory_if_asked()
    data = training_batch(case[1], case[2], device)
    step = _in_mode(implementation, training_step(case, device, data, LATTICE_TABLES[implementation]), device)
    with PeakMemory(device) as memory:
        step()
    return memory.above_start_mib


def _fast_steps(case: tuple, device: str, setting: str, steps: int) -> dict:
    """In this (fresh) process, with malloc's ``setting`` (keep / default): the fast step's median times.
    ``default`` is glibc's own whatever ``EGOFLOW_CPU_ALLOCATOR`` says: the fresh process forks from a server
    that never applied the setting."""
    if setting == "keep":
        keep_freed_memory_if_asked(force=True)
    step = _in_mode("fast", training_step(case, device, training_batch(case[1], case[2], device)))
    timing = median_time(step, steps, device)
    return {"wall": timing.wall_s, "cpu": timing.cpu_s}


def _allocator_compare(case: tuple, device: str, rounds: int, steps: int) -> dict:
    """Fresh processes with glibc's default malloc and with the kept memory, alternating: medians."""
    results = {setting: [] for setting in ALLOCATOR_SETTINGS}
    for _ in range(max(rounds, 1)):
        for setting in ALLOCATOR_SETTINGS:
            results[setting].append(in_fresh_process(_fast_steps, case, device, setting, steps, device=device))
    median = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
    return {setting: {kind: median([r[kind] for r in runs]) for kind in ("wall", "cpu")}
            for setting, runs in results.items()}


def _evaluation(device: str, pairs: int, points: int, repeats: int) -> dict:
    """`egoflow test` of the shipped tiny checkpoint on the same pairs, both paths alternating: s/pair."""
    from egoflow.data_prep.synthetic.pairs import write_synthetic_pairs
    from egoflow.layers.lattice_ops import use_naive_ops
    from egoflow.evaluation.suite import TestOptions, run_tests
    from egoflow.data.config import DataConfig

    keep_freed_memory_if_asked()
    reported = {name: [] for name in STEPS}  # the s/pair `egoflow test` itself reports
    command = {name: [] for name in STEPS}   # the whole call, per pair
    epe = {}
    with tempfile.TemporaryDirectory() as tmp:
        write_synthetic_pairs(Path(tmp) / "data", pairs=pairs, seed=SEED, scenes="flyingthings", val_fraction=0.0)
        for repeat in range(max(repeats, 1) + 1):  # the first round warms up
            for name in STEPS:
                opts = TestOptions(data=[Path(tmp) / "data" / "train.h5"], out=Path(tmp) / name, points=points,
                                   seed=DataConfig().eval_seed, device=device, renders=0,
                                   precision="bf16-mixed" if name == "bf16" else "32-true")
                with use_naive_ops(name == "reference"):
                    start = time.perf_counter()
                    result = run_tests(opts, EVAL_CHECKPOINT)[0]  # load_checkpoint resolves pretrained:NAME
                    elapsed = time.perf_counter() - start
                epe[name] = float(result.means["EPE3D"])
                if repeat:
                    reported[name].append(result.seconds_per_pair)
                    command[name].append(elapsed / pairs)
    median = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
    return {"s_per_pair": {n: median(v) for n, v in reported.items()},
            "command_s_per_pair": {n: median(v) for n, v in command.items()}, "epe": epe}


def run(device: str = "cpu", repeats: int = 10, quick: bool = False) -> list[BenchRow]:
    threads = f"{torch.get_num_threads()} threads" if device == "cpu" else device
    # A step takes seconds to a minute on 2 cores, and each repeat runs both paths.
    reps = min(repeats, 3) if device == "cpu" else repeats
    rows = []
    for case in QUICK_CASES if quick else CASES:
        preset, batch, points, mode, k = case
        case_reps = 1 if preset == "paper" and device == "cpu" else reps
        result = in_fresh_process(_compare, case, device, case_reps, device=device)
        peaks = {name: in_fresh_process(_first_step_peak, case, device, name, device=device) for name in STEPS}
        wall, cpu, loss, share, flops = result["wall"], result["cpu"], result["loss"], result["matmul"], result["flops"]
        what = f"train step {preset} {batch}x{points} {mode} K={k} ({threads})"
        drift = abs(loss["fast"] - loss["reference"]) / max(abs(loss["reference"]), 1e-12)
        rows.append(BenchRow(
            what, wall["fast"], "s", wall["reference"], "reference ops, same run",
            notes=(f"CPU time {cpu['fast']:.3g} s vs {cpu['reference']:.3g} s "
                   f"({cpu['reference'] / max(cpu['fast'], 1e-12):.2f}x); matmul {share['fast']:.0%} of the step "
                   f"(reference {share['reference']:.0%}); loss after {case_reps + 1} steps rel. diff {drift:.1e}; "
                   f"dense matmuls {flops['fast'] / 1e9:.3g} GFLOP (reference {flops['reference'] / 1e9:.3g}); "
                   f"median of {case_reps}"),
            extra={"cpu_s": {n: cpu[n] for n in IMPLEMENTATIONS}, "matmul_share": share, "loss": loss,
                   "dense_matmul_flops": flops}))
        bf16_drift = abs(loss["bf16"] - loss["fast"]) / max(abs(loss["fast"]), 1e-12)
        rows.append(BenchRow(
            "  fast ops, bf16-mixed", wall["bf16"], "s", wall["fast"], "fast ops float32, same run",
            notes=(f"CPU time {cpu['bf16']:.3g} s vs {cpu['fast']:.3g} s "
                   f"({cpu['fast'] / max(cpu['bf16'], 1e-12):.2f}x); matmul {share['bf16']:.0%} of the step; "
                   f"loss after {case_reps + 1} steps rel. diff to float32 {bf16_drift:.1e}; dense matmuls "
                   f"{flops['bf16'] / 1e9:.3g} GFLOP; median of {case_reps}"),
            extra={"cpu_s": {"bf16": cpu["bf16"], "fast": cpu["fast"]}}))
        memory_notes = "above the start, fresh process per path" if device == "cpu" \
            else "max CUDA memory allocated above the start"
        rows.append(BenchRow("  peak memory, first step", peaks["fast"], "MiB", peaks["reference"],
                             "reference ops, same run", notes=memory_notes))
        rows.append(BenchRow("  peak memory, first step, bf16-mixed", peaks["bf16"], "MiB", peaks["fast"],
                             "fast ops float32, same run", notes=memory_notes))
        if device == "cpu":
            rounds, steps = (1, 2) if preset == "paper" else (2, 3)
            malloc = _allocator_compare(case, device, rounds, steps)
            rows.append(BenchRow(
                "  fast ops, freed memory kept (egoflow.allocator)", malloc["keep"]["wall"], "s",
                malloc["default"]["wall"], "glibc's default malloc, same run",
                notes=(f"CPU time {malloc['keep']['cpu']:.3g} s vs {malloc['default']['cpu']:.3g} s "
                       f"({malloc['default']['cpu'] / max(malloc['keep']['cpu'], 1e-12):.2f}x); fresh processes "
                       f"alternating, median of {rounds} x {steps} steps"),
                extra={"cpu_s": {k: v["cpu"] for k, v in malloc.items()}}))
    pairs, points = QUICK_EVAL if quick else (EVAL_PAIRS, EVAL_POINTS)
    evaluation = in_fresh_process(_evaluation, device, pairs, points, min(reps, 2), device=device)
    per_pair, command, epe = evaluation["s_per_pair"], evaluation["command_s_per_pair"], evaluation["epe"]
    rows.append(BenchRow(f"egoflow test {EVAL_CHECKPOINT}, {pairs} pairs x {points} points ({threads})",
                         per_pair["fast"], "s/pair", per_pair["reference"], "reference ops, same run",
                         notes=f"as egoflow test reports it; the whole call {command['fast']:.3g} vs "
                               f"{command['reference']:.3g} s/pair; EPE3D {epe['fast']:.5f} (reference "
                               f"{epe['reference']:.5f})"))
    rows.append(BenchRow("  egoflow test --precision bf16-mixed", per_pair["bf16"], "s/pair", per_pair["fast"],
                         "fast ops float32, same run",
                         notes=f"the whole call {command['bf16']:.3g} vs {command['fast']:.3g} s/pair; EPE3D "
                               f"{epe['bf16']:.5f} (float32 {epe['fast']:.5f})"))
    return rows
