"""Where a training step's time goes, by function: cProfile over `egoflow bench train`'s fast step.

    OMP_NUM_THREADS=1 python scripts/profile_train_step.py tiny --steps 3 --top 30

Cases as in `egoflow bench train` (tiny 4x512 hybrid K=5, small 4x2048 hybrid K=5, paper 1x8192 full K=1); one
warm-up step per profiled step first. Prints the functions by own time, then by cumulative time, and the wall
time of each profiled step without the profiler.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import torch

from egoflow.bench.train import CASES, _in_mode, training_batch, training_step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("case", choices=[case[0] for case in CASES])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--top", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    case = next(c for c in CASES if c[0] == args.case)
    step = _in_mode("fast", training_step(case, "cpu", training_batch(case[1], case[2], "cpu")))
    for _ in range(args.steps):
        step()
    walls = []
    for _ in range(args.steps):
        start = time.perf_counter()
        step()
        walls.append(time.perf_counter() - start)
    print("step wall time without the profiler [s]:", " ".join(f"{w:.3f}" for w in walls))
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(args.steps):
        step()
    profiler.disable()
    stats = pstats.Stats(profiler)
    print(f"(totals over {args.steps} steps)")
    stats.sort_stats("tottime").print_stats(args.top)
    stats.sort_stats("cumtime").print_stats(args.top)


if __name__ == "__main__":
    main()
