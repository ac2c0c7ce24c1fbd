"""Does `torch.compile` pay for a training step on the CPU? Compile time, then eager against compiled steps.

    OMP_NUM_THREADS=1 python scripts/compile_probe.py tiny --target step --steps 6

Cases as in `egoflow bench train`, fast ops, float32. ``--target step`` compiles the whole loss
(``EgoFlowModule.loss_terms``, the fast lattice kernels left eager: dynamo splits the graph around them),
``--target dense`` only the dense per-scale work that traces whole: the 1x1 stacks after each lattice
convolution (``TapStack.finish``) and the per-point MLPs (``PointMLP.forward``). Both with
``dynamic=True``, since the lattices' sizes change every step. One process: the first compiled steps (where
compilation and recompilation happen), then eager and compiled steps alternating, each step's clouds shifted
anew (new lattice sizes, as new samples give), the two paths of a pair on the same clouds and dropout masks,
so their losses must agree. Prints the compile cost, the steady step times, the ratio, the recompilations
and the number of steps after which the compiled path has paid for its compilation.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch._dynamo
from torch._dynamo.utils import counters

from egoflow.bench.train import CASES, training_batch, training_module


def _keep_fast_ops_eager() -> None:
    """Run the fast lattice kernels outside dynamo: their per-tensor operator caches do not trace, and their
    sparse products and compiled loops are opaque to it anyway (graph breaks either way)."""
    from egoflow.layers.fast import kernels

    for name in ("splat", "slice_features", "blur_multiply_first", "blur_by_tap", "correlation_patch"):
        setattr(kernels, name, torch._dynamo.disable(getattr(kernels, name)))


def step_function(case, batch_data, target: str):
    """A seeded forward-backward of the case's module, eager or compiled (no optimiser step: both paths see
    the same weights)."""
    from egoflow.layers.bcl import TapStack
    from egoflow.models.mlp import PointMLP

    module = training_module(case, "cpu")
    eager_methods = (TapStack.finish, PointMLP.forward)
    if target == "dense":
        compiled_methods = tuple(torch.compile(m, dynamic=True) for m in eager_methods)
    else:
        _keep_fast_ops_eager()
        compiled_loss = torch.compile(module.loss_terms, dynamic=True)

    def step(use_compiled: bool, seed: int) -> float:
        # a new shift of both clouds per step, as training's new samples give: new lattice sizes
        shift = torch.randn(3, generator=torch.Generator().manual_seed(seed)) * 0.05
        batch = {**batch_data, "pc1": batch_data["pc1"] + shift, "pc2": batch_data["pc2"] + shift}
        torch.manual_seed(seed)
        module.zero_grad(set_to_none=True)
        if target == "dense" and use_compiled:
            TapStack.finish, PointMLP.forward = compiled_methods
        try:
            loss = compiled_loss if use_compiled and target == "step" else module.loss_terms
            total = loss(batch)["total"]
            total.backward()
        finally:
            TapStack.finish, PointMLP.forward = eager_methods
        return float(total.detach())
    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("case", choices=[case[0] for case in CASES])
    parser.add_argument("--target", choices=["step", "dense"], default="dense")
    parser.add_argument("--steps", type=int, default=6, help="timed steps per path after the compilation")
    parser.add_argument("--warm", type=int, default=3, help="compiled steps counted as compilation")
    args = parser.parse_args()
    torch.set_num_threads(1)

    torch._dynamo.config.cache_size_limit = 64
    case = next(c for c in CASES if c[0] == args.case)
    step = step_function(case, training_batch(case[1], case[2], "cpu"), args.target)

    start = time.perf_counter()
    step(False, 0)
    first_eager = time.perf_counter() - start
    warm = []
    for i in range(args.warm):
        start = time.perf_counter()
        step(True, 1 + i)
        warm.append(time.perf_counter() - start)
    eager_t, compiled_t, diffs = [], [], []
    for i in range(args.steps):
        seed = 100 + i
        start = time.perf_counter()
        a = step(False, seed)
        eager_t.append(time.perf_counter() - start)
        start = time.perf_counter()
        b = step(True, seed)
        compiled_t.append(time.perf_counter() - start)
        diffs.append(abs(a - b) / max(abs(a), 1e-12))
    e, c = statistics.median(eager_t), statistics.median(compiled_t)
    compile_cost = sum(warm) - args.warm * c
    print(f"case {args.case}, target {args.target}, 1 thread, torch {torch.__version__}")
    print(f"first eager step {first_eager:.3f} s; first compiled steps " + " ".join(f"{w:.2f}" for w in warm) + " s")
    print(f"steady: eager {e:.3f} s, compiled {c:.3f} s (medians of {args.steps}, alternating): {e / c:.2f}x")
    print(f"compilation ~{compile_cost:.1f} s; graph breaks {sum(counters['graph_break'].values())}, "
          f"graphs {counters['stats'].get('unique_graphs', 0)}, recompilations {sum(counters['recompiles'].values())}")
    print(f"pays after ~{compile_cost / (e - c):.0f} steps" if e > c else "never pays: the compiled step is not faster")
    print(f"loss relative difference, largest over the alternating steps: {max(diffs):.2e}")


if __name__ == "__main__":
    main()
