"""Neighbour offsets of a permutohedral-lattice filter, in the reference's tap order.

In the (d+1)-dimensional elevated frame, one step along lattice direction a adds
``(d+1)·e_a - 1``. A filter of radius r reaches every combination of n_a ∈ 0..r
steps along the d+1 directions; a step along all d+1 directions at once is the
zero vector, so only tuples with some n_a = 0 are distinct: (r+1)^(d+1) - r^(d+1)
taps. They are enumerated lexicographically with direction 0 the most
significant digit, which for r = 1 is the golden ``filter_offsets_r1`` order
(tap j = 8·n_0 + 4·n_1 + 2·n_2 + n_3, tap 0 the centre). For r > 1 this is our
own order (the golden data only record r = 1); it fixes the meaning of conv
weights, so keep it stable.
"""

from __future__ import annotations

import functools

import torch


@functools.lru_cache(maxsize=None)
def _offsets(radius: int, d: int) -> torch.Tensor:
    steps = torch.arange(radius + 1)
    n = torch.cartesian_prod(*([steps] * (d + 1))).reshape(-1, d + 1)  # lexicographic, digit 0 first
    n = n[(n == 0).any(dim=1)]
    return (d + 1) * n - n.sum(dim=1, keepdim=True)


def neighbor_offsets(radius: int, d: int = 3) -> torch.LongTensor:
    """The (T, d+1) int64 lattice offsets of a radius-``radius`` filter; row 0 is the centre."""
    if not isinstance(radius, int) or radius < 0:
        raise ValueError(f"filter radius must be an integer >= 0, got {radius!r}")
    if not isinstance(d, int) or d < 1:
        raise ValueError(f"lattice dimension d must be an integer >= 1, got {d!r}")
    return _offsets(radius, d).clone()


def num_taps(radius: int, d: int = 3) -> int:
    """(r+1)^(d+1) - r^(d+1): the number of taps of a radius-r filter."""
    return (radius + 1) ** (d + 1) - radius ** (d + 1)
