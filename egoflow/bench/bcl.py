"""`egoflow bench bcl`: the heaviest BCL layer (bcn1_-like UpBCL), ours against the reference-style computation.

bcn1_ blurs 580 -> 1024 -> 1024 channels over 15 taps on the scale-0 lattice (≈18.6k vertices for
two 8192-point clouds) and slices onto the 8192 input points; it is 2.99 s of the reference's
7.25 s forward (docs/LATTICE_NOTES.md, 2-core CPU). The baseline measured in the same run computes what
the reference does: gather into a (1, C, 15, H) tensor, Conv2d with (15, 1) kernels, a 1x1 Conv2d,
slice. The lattice tables are random (timing only): uniform neighbour indices with a fraction of
absent taps (51% was measured at scale 0 on an 8192-point street scene, 63% on the 2048-point
golden scene), and a fully populated table as the worst case for our per-tap kernel.
The full run takes minutes (every repeat runs both implementations forward and forward+backward,
for both tables): use ``--repeats 3`` on a shared machine, ``--quick`` for a smoke run.
"""

from __future__ import annotations

from typing import Callable, Optional

import torch
import torch.nn.functional as F
from torch import Tensor

from egoflow.bench.peak_memory import peak_in_fresh_process
from egoflow.bench.rows import BenchRow
from egoflow.bench.timing import median_time
from egoflow.lattice.types import CloudLattice, LatticeScale
from egoflow.layers.bcl import UpBCL
from egoflow.layers.corr import CorrBCL

REFERENCE_FORWARD_S = 2.99  # bcn1_ forward of the published code, docs/LATTICE_NOTES.md (2-core CPU, 2 threads, another day)
IN_CHANNELS, WIDTHS, TAPS = 580, (1024, 1024), 15
ABSENT_FRACTION = 0.51
# corr1: scale 2 (5473 / 5601 vertices for the docs/LATTICE_NOTES.md scene), 64 features, [32, 32] then [64, 64].
REFERENCE_CORR_S = 1.60
CORR_FEATURES, CORR_WIDTHS, CORR_OUT, CORR_VERTICES = 64, (32, 32), (64, 64), (5473, 5601)
CORR_ABSENT = (0.22, 0.35)  # absent patch / displaced-patch taps at scale 2 of the golden scene
QUICK_UP, QUICK_CORR = (256, 512), (256, 256)  # (points, vertices), (H1, H2) of a smoke run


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


def random_scale(h1: int, h2: int, device: str, gen: torch.Generator) -> LatticeScale:
    """Correlation tables only (no previous correlation, so the point tables are not read)."""
    corr_pc1 = torch.randint(0, h1, (h1, TAPS), generator=gen)
    corr_pc1[torch.rand(h1, TAPS, generator=gen) < CORR_ABSENT[0]] = -1
    corr_pc1[:, 0] = torch.arange(h1)
    corr_pc2 = torch.randint(0, h2, (h1, TAPS, TAPS), generator=gen)
    corr_pc2[torch.rand(h1, TAPS, TAPS, generator=gen) < CORR_ABSENT[1]] = -1
    return LatticeScale(scale_factor=1.0, pc1=random_cloud(0, h1, 0.0, device, gen),
                        pc2=random_cloud(0, h2, 0.0, device, gen),
                        corr_pc1=corr_pc1.to(device), corr_pc2=corr_pc2.to(device))


def corr_reference_style(layer: CorrBCL, feat1: Tensor, feat2: Tensor, scale: LatticeScale) -> Tensor:
    """The reference's correlation: pc1 patch repeated over displacements, Conv3d over patch taps, Conv2d."""
    def zero_column(table: Tensor) -> Tensor:
        return torch.cat([table.new_zeros(1, table.shape[1]), table]).T
    second = zero_column(feat2)[:, scale.corr_pc2.permute(1, 2, 0) + 1]           # (C, I, J, H1)
    first = zero_column(feat1)[:, scale.corr_pc1.T + 1][:, None].expand_as(second)
    x = torch.cat([first, second])[None]                                          # (1, C1+C, I, J, H1)
    patch, displacement, slope = layer.patch, layer.displacement, layer.patch.leaky_slope
    x = F.conv3d(x, patch.tap_weight.permute(2, 1, 0)[:, :, None, :, None], patch.tap_bias)
    for linear in patch.mixes:
        x = F.conv3d(F.leaky_relu(x, slope), linear.weight[..., None, None, None], linear.bias)
    x = F.leaky_relu(x, slope)[:, :, :, 0]                                        # (1, c, I, H1)
    x = F.conv2d(x, displacement.tap_weight.permute(2, 1, 0)[..., None], displacement.tap_bias)
    for linear in displacement.mixes:
        x = F.conv2d(F.leaky_relu(x, slope), linear.weight[..., None, None], linear.bias)
    return x[0, :, 0].T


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


def inference(compute: Callable[[Tensor], Tensor], table: Tensor) -> Callable[[], None]:
    def step() -> None:
        with torch.no_grad():
            compute(table)
    return step


def forward_backward(compute: Callable[[Tensor], Tensor], table: Tensor) -> Callable[[], None]:
    def step() -> None:
        source = table.detach().requires_grad_()
        compute(source).square().mean().backward()
    return step


def compare(what: str, ours: Callable[[Tensor], Tensor], theirs: Callable[[Tensor], Tensor], source: Tensor,
            repeats: int, device: str, reference_s: Optional[float], memory_case: tuple) -> list[BenchRow]:
    """Forward and forward+backward rows, ours against the reference-style computation of the same run."""
    with torch.no_grad():
        expected = theirs(source)
        agreement = float((ours(source) - expected).abs().max() / expected.abs().max())
        ours_fwd = median_time(lambda: ours(source), repeats, device).wall_s
        ref_fwd = median_time(lambda: theirs(source), repeats, device).wall_s
    ours_train = median_time(forward_backward(ours, source), repeats, device).wall_s
    ref_train = median_time(forward_backward(theirs, source), repeats, device).wall_s
    notes = f"random tables; max rel. diff to baseline {agreement:.1e}; median of {repeats}"
    rows = [BenchRow(f"{what}: forward", ours_fwd, "s", ref_fwd, "reference-style, same run", notes=notes,
                     reference=reference_s, reference_name="published code, real lattice, docs/LATTICE_NOTES.md")]
    rows.append(BenchRow(f"{what}: forward+backward", ours_train, "s", ref_train, "reference-style, same run",
                         notes=notes))
    for name, training in (("forward", False), ("forward+backward", True)):
        ours_mib, ref_mib = (peak_in_fresh_process(memory_step, *memory_case, implementation, training, device=device)
                             for implementation in ("ours", "reference-style"))
        rows.append(BenchRow(f"{what}: {name} peak memory", ours_mib, "MiB", ref_mib, "reference-style, same run",
                             notes="above the inputs and weights, first run in a fresh process"))
    return rows


def up_case(quick: bool, absent: float, device: str, gen: torch.Generator):
    """The bcn1_-like layer, its input table and a lattice: (ours, reference-style, input)."""
    points, vertices = QUICK_UP if quick else (8192, 18606)
    layer = UpBCL(IN_CHANNELS, WIDTHS, taps=TAPS).to(device)
    with torch.no_grad():
        layer.bias.normal_(0.0, 0.1)
    table = torch.randn(vertices, IN_CHANNELS, generator=gen).to(device)
    cloud = random_cloud(points, vertices, absent, device, gen)
    return (lambda t: layer(t, cloud)), (lambda t: reference_style(layer, t, cloud)), table


def corr_case(quick: bool, device: str, gen: torch.Generator):
    """The corr1-like layer and its inputs: (ours, reference-style, pc1 features)."""
    h1, h2 = QUICK_CORR if quick else CORR_VERTICES
    corr = CorrBCL(CORR_FEATURES, 0, CORR_WIDTHS, CORR_OUT).to(device)
    scale = random_scale(h1, h2, device, gen)
    feat1 = torch.randn(h1, CORR_FEATURES, generator=gen).to(device)
    feat2 = torch.randn(h2, CORR_FEATURES, generator=gen).to(device)
    return (lambda f: corr(f, feat2, scale)), (lambda f: corr_reference_style(corr, f, feat2, scale)), feat1


def memory_step(kind: str, quick: bool, absent: float, device: str, implementation: str, training: bool):
    """A case rebuilt in a fresh process, and the step whose peak memory is measured."""
    gen = torch.Generator().manual_seed(0)
    ours, theirs, source = up_case(quick, absent, device, gen) if kind == "up" else corr_case(quick, device, gen)
    compute = ours if implementation == "ours" else theirs
    return forward_backward(compute, source) if training else inference(compute, source)


def run(device: str = "cpu", repeats: int = 10, quick: bool = False) -> list[BenchRow]:
    points, vertices = QUICK_UP if quick else (8192, 18606)
    gen = torch.Generator().manual_seed(0)
    threads = f"{torch.get_num_threads()} threads" if device == "cpu" else device
    published = not quick and device == "cpu"
    rows = []

    size = f"{IN_CHANNELS}->{WIDTHS[-1]}, {TAPS} taps, H={vertices}, P={points}"
    for absent in (ABSENT_FRACTION,) if quick else (ABSENT_FRACTION, 0.0):  # quick: the measured table only
        ours, theirs, table = up_case(quick, absent, device, gen)
        rows += compare(f"bcn1_-like UpBCL ({size}, {absent:.0%} taps absent, {threads})", ours, theirs,
                        table, repeats, device, REFERENCE_FORWARD_S if published else None,
                        memory_case=("up", quick, absent, device))

    h1, h2 = QUICK_CORR if quick else CORR_VERTICES
    ours, theirs, feat1 = corr_case(quick, device, gen)
    rows += compare(f"corr1-like CorrBCL ({CORR_FEATURES} features, 15x15 taps, H1={h1}, H2={h2}, {threads})",
                    ours, theirs, feat1, repeats, device, REFERENCE_CORR_S if published else None,
                    memory_case=("corr", quick, 0.0, device))
    return rows
