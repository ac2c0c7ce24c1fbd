"""`egoflow bench bcl`: the heaviest BCL layer (bcn1_-like UpBCL), ours against the reference-style computation.

bcn1_ blurs 580 -> 1024 -> 1024 channels over 15 taps on the scale-0 lattice (≈18.6k vertices for
two 8192-point clouds) and slices onto the 8192 input points; it is 2.99 s of the reference's
7.25 s forward (LATTICE_NOTES, 2-core CPU). The baseline measured in the same run computes what
the reference does: gather into a (1, C, 15, H) tensor, Conv2d with (15, 1) kernels, a 1x1 Conv2d,
slice. The lattice tables are random (timing only): uniform neighbour indices with a fraction of
absent taps (51% was measured at scale 0 on an 8192-point street scene, 63% on the 2048-point
golden scene), and a fully populated table as the worst case for our per-tap kernel.
The full run takes minutes (every repeat runs both implementations forward and forward+backward,
for both tables): use ``--repeats 3`` on a shared machine, ``--quick`` for a smoke run.
"""

from __future__ import annotations

import statistics
import time
from typing import Callable

import torch
import torch.nn.functional as F
from torch import Tensor

from egoflow.bench.report import BenchRow
from egoflow.lattice.types import CloudLattice
from egoflow.layers import UpBCL

REFERENCE_FORWARD_S = 2.99  # bcn1_ forward of the published code, LATTICE_NOTES (2-core CPU, 2 threads)
IN_CHANNELS, WIDTHS, TAPS = 580, (1024, 1024), 15
ABSENT_FRACTION = 0.51


def random_cloud(points: int, vertices: int, absent: float, device: str, gen: torch.Generator) -> CloudLattice:
    """Random tables of the right shapes: timing only, no geometry."""
    neighbors = torch.randint(0, vertices, (vertices, TAPS), generator=gen)
    neighbors[torch.rand(vertices, TAPS, generator=gen) < absent] = -1
    neighbors[:, 0] = torch.arange(vertices)
    weights = torch.rand(points, 4, generator=gen)
    zeros = torch.zeros(points, dtype=torch.int64, device=device)
    return CloudLattice(
        barycentric=(weights / weights.sum(1, keepdim=True)).to(device),
        offsets=torch.randint(0, vertices, (points, 4), generator=gen).to(device),
        el_minus_gr=torch.zeros(points, 4, device=device), blur_neighbors=neighbors.to(device),
        keys=torch.zeros(vertices, 4, dtype=torch.int64, device=device), point_batch=zeros,
        vertex_batch=torch.zeros(vertices, dtype=torch.int64, device=device),
        vertex_counts=torch.tensor([vertices], device=device))


def reference_style(layer: UpBCL, table: Tensor, cloud: CloudLattice) -> Tensor:
    """The reference's computation with the same weights: channels-first gather, Conv2d, slice."""
    stack = layer.blur
    taps, channels, width = stack.tap_weight.shape
    padded = torch.cat([table.new_zeros(1, channels), table]).T              # (C, H+1): zero column first
    gathered = padded[:, cloud.blur_neighbors.T + 1][None]                    # (1, C, 15, H)
    x = F.conv2d(gathered, stack.tap_weight.permute(2, 1, 0)[..., None], stack.tap_bias)
    for i, linear in enumerate(stack.mixes):
        x = F.leaky_relu(x, stack.leaky_slope)
        x = F.conv2d(x, linear.weight[..., None, None], linear.bias)
    blurred = x[0, :, 0]                                                      # (C_out, H)
    sliced = (blurred[:, cloud.offsets.T] * cloud.barycentric.T[None]).sum(1)  # (C_out, P)
    return sliced.T + layer.bias


def median_seconds(step: Callable[[], object], repeats: int, device: str) -> float:
    def timed() -> float:
        start = time.perf_counter()
        step()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        return time.perf_counter() - start
    timed()  # warm-up
    return statistics.median(timed() for _ in range(repeats))


def forward_backward(compute: Callable[[Tensor], Tensor], table: Tensor) -> Callable[[], None]:
    def step() -> None:
        source = table.detach().requires_grad_()
        compute(source).square().mean().backward()
    return step


def run(device: str = "cpu", repeats: int = 10, quick: bool = False) -> list[BenchRow]:
    points, vertices = (1024, 2048) if quick else (8192, 18606)
    gen = torch.Generator().manual_seed(0)
    layer = UpBCL(IN_CHANNELS, WIDTHS, taps=TAPS).to(device)
    with torch.no_grad():
        layer.bias.normal_(0.0, 0.1)
    table = torch.randn(vertices, IN_CHANNELS, generator=gen).to(device)
    size = f"{IN_CHANNELS}->{WIDTHS[-1]}, {TAPS} taps, H={vertices}, P={points}"
    threads = f"{torch.get_num_threads()} threads" if device == "cpu" else device
    rows = []
    for absent in (ABSENT_FRACTION, 0.0):
        cloud = random_cloud(points, vertices, absent, device, gen)
        ours = lambda t: layer(t, cloud)  # noqa: E731
        theirs = lambda t: reference_style(layer, t, cloud)  # noqa: E731
        with torch.no_grad():
            agreement = float((ours(table) - theirs(table)).abs().max() / theirs(table).abs().max())
            ours_fwd = median_seconds(lambda: ours(table), repeats, device)
            ref_fwd = median_seconds(lambda: theirs(table), repeats, device)
        ours_train = median_seconds(forward_backward(ours, table), repeats, device)
        ref_train = median_seconds(forward_backward(theirs, table), repeats, device)
        what = f"bcn1_-like UpBCL ({size}, {absent:.0%} taps absent, {threads})"
        notes = f"random tables; max rel. diff to baseline {agreement:.1e}; median of {repeats}"
        rows.append(BenchRow(f"{what}: forward", ours_fwd, "s", ref_fwd, "reference-style Conv2d, same run",
                             notes=notes))
        if not quick and device == "cpu":
            rows.append(BenchRow(f"{what}: forward", ours_fwd, "s", REFERENCE_FORWARD_S,
                                 "published code (LATTICE_NOTES, 2-core CPU)", notes="real lattice there"))
        rows.append(BenchRow(f"{what}: forward+backward", ours_train, "s", ref_train,
                             "reference-style Conv2d, same run", notes=notes))
    return rows
