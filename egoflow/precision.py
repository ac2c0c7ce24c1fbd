"""Numeric precision: the precisions egoflow runs in, on which devices, and the float32 regions inside autocast.

The rule (docs/DESIGN.md "Mixed precision"): under ``bf16-mixed`` (and ``16-mixed`` on CUDA) autocast runs
the dense products (the lattice convolutions' per-tap matmuls, the 1x1 layers, the point MLPs, the fully
connected layers) in the half type; the lattice (positions, barycentric weights, hashing), the sparse
lattice products, the reductions over vertices, the pose composition and the losses stay float32.
"""

from __future__ import annotations

import contextlib
from typing import ContextManager, Optional

import torch
from torch import Tensor

from egoflow.base.errors import EgoflowError

# Lightning's names of the precisions this model trains in. The ``-true`` half types are absent: they cast
# the clouds themselves to 16 bits, too coarse for the lattice positions.
PRECISIONS = ("64-true", "32-true", "bf16-mixed", "16-mixed")
# ``egoflow test`` / ``predict``: the model's own float32 weights, with or without autocast.
INFERENCE_PRECISIONS = ("32-true", "bf16-mixed", "16-mixed")
_AUTOCAST_DTYPE = {"bf16-mixed": torch.bfloat16, "16-mixed": torch.float16}
_HALF_TYPES = (torch.bfloat16, torch.float16)


class PrecisionError(EgoflowError, ValueError):
    """A precision the chosen device cannot run."""


def precision_problem(precision: str, device_type: str) -> Optional[str]:
    """Why ``precision`` cannot run on a ``device_type`` device (``cpu``, ``cuda``, ...), or None."""
    if precision not in _AUTOCAST_DTYPE:
        return None
    if device_type not in ("cpu", "cuda"):
        return f"{precision} needs a CPU or a CUDA device, not {device_type}"
    if precision == "16-mixed" and device_type == "cpu":
        # Lightning would swap in bf16-mixed with a warning; the user asked for something else
        return "16-mixed (float16 autocast) needs a CUDA device; on the CPU use bf16-mixed"
    if precision == "bf16-mixed" and device_type == "cuda" and not torch.cuda.is_bf16_supported():
        return "bf16-mixed needs a GPU with bfloat16 support; this one has none: use 16-mixed or 32-true"
    return None


def accelerator_device_type(accelerator: str) -> Optional[str]:
    """The torch device type a Lightning ``accelerator`` name trains on (``auto`` as Lightning picks it),
    or None for one egoflow does not know (Lightning then judges it)."""
    name = accelerator.lower()
    if name == "auto":
        if torch.cuda.is_available():
            return "cuda"
        return "mps" if torch.backends.mps.is_available() else "cpu"
    return {"cpu": "cpu", "gpu": "cuda", "cuda": "cuda", "mps": "mps"}.get(name)


def check_precision(precision: str, device_type: Optional[str]) -> None:
    """Raise :class:`PrecisionError` if ``precision`` cannot run on a ``device_type`` device (None: unknown,
    not checked)."""
    problem = None if device_type is None else precision_problem(precision, device_type)
    if problem is not None:
        raise PrecisionError(problem)


def autocast(precision: str, device_type: str) -> ContextManager:
    """The autocast region of ``precision`` on a ``device_type`` device (nothing for the ``-true`` ones)."""
    dtype = _AUTOCAST_DTYPE.get(precision)
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type, dtype=dtype)


def float32_region(device: torch.device | str) -> ContextManager:
    """Autocast off on ``device``'s type: what runs inside keeps its inputs' types."""
    return torch.autocast(torch.device(device).type, enabled=False)


def full_precision(x: Tensor) -> Tensor:
    """``x`` as float32 if it is a half type (an autocast output), else unchanged (float64 stays float64)."""
    return x.float() if x.dtype in _HALF_TYPES else x


def matmul_dtype(device: torch.device, dtype: torch.dtype) -> torch.dtype:
    """The type a dense product on ``device`` computes in: autocast's where it is on, else ``dtype``. A
    kernel that casts its table once to this type gathers half the bytes and spares autocast a cast per tap."""
    if dtype.is_floating_point and torch.is_autocast_enabled(device.type):
        return torch.get_autocast_dtype(device.type)
    return dtype
