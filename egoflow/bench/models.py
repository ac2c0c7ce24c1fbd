"""`egoflow bench models`: whole-network inference and training steps at the paper's widths.

Inputs: two 8192-point clouds of the street-like scene of docs/LATTICE_NOTES.md (the scene the
reference was measured on), batch 1, float32, lattice built inside the model ("exact" mode).
Same-run baselines: a float32 matmul (543 GFLOP, the reference's count for that forward, / our
time, beside the matmul rate, says how close to the machine's throughput we run; we skip absent
neighbours, so it can exceed 100%) and, for EgoFlow, our HPLFlowNet forward. The reference
HPLFlowNet's published figures (this machine kind, another day: 7.25 s at 2 threads, 11.5 s at 1;
2.5 GiB peak RSS; train step 26.8 s, 4.0 GiB) are printed beside ours, not divided. Each case
runs in a fresh process, and its memory is that process's whole peak RSS (``ru_maxrss``), as the
reference's figure is. ``quick`` uses the w8 widths, 1024 points, K = 1 and 2, and one training
step of batch 2 (a smoke run: the reference figures do not apply to it).
"""

from __future__ import annotations

import os
import resource

import torch

from egoflow.bench.machine import MATMUL_SIZE, matmul_gflops
from egoflow.bench.peak_memory import in_fresh_process
from egoflow.bench.rows import BenchRow
from egoflow.bench.timing import median_time

REFERENCE = "reference HPLFlowNet, docs/LATTICE_NOTES.md, 2-core CPU, 2 threads"
REFERENCE_FORWARD_S = {2: 7.25, 1: 11.5}  # by thread count
REFERENCE_FORWARD_GIB = 2.5
REFERENCE_TRAIN_STEP_S = 12.6 + 14.2
REFERENCE_TRAIN_GIB = 4.0
REFERENCE_HPLFLOWNET_PARAMS = 19_303_843  # float parameters of the published model (golden README)
FORWARD_GFLOP = 543.0       # the reference's HPLFlowNet forward on that input (docs/LATTICE_NOTES.md)


def _peak_gib(device: str) -> float:
    if device.startswith("cuda"):
        return torch.cuda.max_memory_allocated() / 2**30
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux


def _case(case: dict) -> tuple[float, float]:
    """One measurement in this (fresh) process: (median seconds, peak GiB of the whole process)."""
    from egoflow.bench.lattice import street_scene
    from egoflow.models.egoflow_net import build_model

    device, repeats = case["device"], case["repeats"]
    torch.manual_seed(0)
    model = build_model(case["preset"], variant=case["variant"]).to(device)
    clouds = [street_scene(case["points"], seed=b) for b in range(case["batch"])]
    pc1 = torch.stack([torch.from_numpy(a) for a, _ in clouds]).to(device)
    pc2 = torch.stack([torch.from_numpy(b) for _, b in clouds]).to(device)
    if case["train"]:
        model.train()
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)

        def step():
            optimizer.zero_grad(set_to_none=True)
            out = model(pc1, pc2, iters=case["iters"])
            out.flow.square().sum().backward()
            optimizer.step()
    else:
        model.eval()

        def step():
            with torch.inference_mode():
                model(pc1, pc2, iters=case["iters"])
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    seconds = median_time(step, repeats, device).wall_s
    return seconds, _peak_gib(device)


def _in_fresh_process(case: dict) -> tuple[float, float]:
    return in_fresh_process(_case, case, device=case["device"])


def run(device: str = "cpu", repeats: int = 10, quick: bool = False) -> list[BenchRow]:
    preset, points = ("w8", 1024) if quick else ("paper", 8192)
    threads = torch.get_num_threads()
    where = f"{preset} widths, {points} points, {threads} threads" if device == "cpu" else f"{preset} widths, {points} points, {device}"
    base = dict(device=device, preset=preset, points=points, batch=1, train=False)
    # Whole-network steps take seconds on a CPU: a few repeats give a stable median.
    reps = min(repeats, 3) if device == "cpu" else repeats
    rows = []

    from egoflow.models.egoflow_net import build_model

    counts = build_model(preset).parameter_counts()
    for part, n in counts.items():
        is_hpl = part == "flow_net" and preset == "paper"
        rows.append(BenchRow(f"parameters: {part} ({preset})", n, "params", higher_is_better=True,
                             reference=REFERENCE_HPLFLOWNET_PARAMS if is_hpl else None,
                             reference_name="published HPLFlowNet" if is_hpl else "",
                             notes=("the published count exactly" if n == REFERENCE_HPLFLOWNET_PARAMS else
                                    f"{n - REFERENCE_HPLFLOWNET_PARAMS:+d} against the published count")
                             if is_hpl else ""))

    size = 1024 if quick else MATMUL_SIZE
    gflops = matmul_gflops(device, repeats, size)
    load = os.getloadavg()[0]
    rows.append(BenchRow(f"float32 matmul {size}^3 ({device}, {threads} threads)", gflops, "GFLOP/s",
                         higher_is_better=True, notes=f"attainable throughput, same run; load average {load:.1f} "
                                                      f"on {os.cpu_count()} cores at the start"))

    hpl_s, hpl_gib = _in_fresh_process(base | dict(variant="total", iters=1, repeats=reps))
    full = not quick and device == "cpu" and threads in REFERENCE_FORWARD_S
    achieved = FORWARD_GFLOP / hpl_s
    reference = REFERENCE.replace("2 threads", f"{threads} thread{'s' if threads > 1 else ''}")
    rows.append(BenchRow(f"HPLFlowNet forward, eval, batch 1 ({where})", hpl_s, "s",
                         reference=REFERENCE_FORWARD_S.get(threads) if full else None,
                         reference_name=reference if full else "",
                         notes=f"{achieved:.0f} GFLOP/s-equivalent = {achieved / gflops:.0%} of the matmul above"
                         if full else ""))
    rows.append(BenchRow("  peak memory", hpl_gib, "GiB", reference=REFERENCE_FORWARD_GIB if full else None,
                         reference_name=reference if full else "",
                         notes="whole-process peak RSS" if device == "cpu" else "max CUDA memory allocated"))
    for k in (1, 2) if quick else (1, 5):
        s, gib = _in_fresh_process(base | dict(variant="decomposed", iters=k, repeats=reps))
        rows.append(BenchRow(f"EgoFlow forward K = {k}, eval, batch 1 ({where})", s, "s", hpl_s,
                             "our HPLFlowNet forward, same run", notes=f"whole-process peak {gib:.2f} GiB"))
    for batch in (2,) if quick else (1, 4):
        # A full-width batch-4 step takes about a minute on 2 cores: one timed run after the warm-up.
        train_reps = 1 if batch > 1 and full else min(reps, 2)
        s, gib = _in_fresh_process(base | dict(variant="total", iters=1, repeats=train_reps, train=True,
                                               batch=batch))
        ref = full and batch == 1 and threads == 2
        rows.append(BenchRow(f"HPLFlowNet train step (fwd + bwd + Adam), batch {batch} ({where})", s, "s",
                             reference=REFERENCE_TRAIN_STEP_S if ref else None, reference_name=REFERENCE if ref else "",
                             notes=f"whole-process peak {gib:.2f} GiB"
                             + (f" (published reference {REFERENCE_TRAIN_GIB} GiB)" if ref else "")))
    return rows
