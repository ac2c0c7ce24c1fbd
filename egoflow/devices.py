"""Which torch devices egoflow runs on, checked before any work: the CLI's ``--device`` and the API's ``device``."""

from __future__ import annotations

import torch

from egoflow.base.errors import EgoflowError


class DeviceError(EgoflowError, ValueError):
    """A device string that is no torch device, or a device this machine does not have."""


def check_device(value: str | torch.device) -> torch.device:
    """``value`` (cpu, cuda, cuda:1, mps) as a device this machine has; otherwise a one-line DeviceError."""
    try:
        device = torch.device(value)
    except (RuntimeError, ValueError, TypeError):  # TypeError: not a string at all (None, 1.5)
        raise DeviceError(f"{str(value)!r}: not a torch device (e.g. cpu, cuda, cuda:1)") from None
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise DeviceError(f"{str(value)!r}: this machine has no CUDA device")
        if device.index is not None and device.index >= count:
            raise DeviceError(f"{str(value)!r}: this machine has {count} CUDA device(s), cuda:0..cuda:{count - 1}")
    elif device.type == "mps" and not torch.backends.mps.is_available():
        raise DeviceError(f"{str(value)!r}: this machine has no MPS device")
    elif device.type not in ("cpu", "cuda", "mps"):
        raise DeviceError(f"{str(value)!r}: egoflow runs on cpu, cuda or mps")
    # torch numbers the CPU and MPS as one device each: cpu:9 parses, but a checkpoint mapped there fails
    if device.type in ("cpu", "mps") and device.index not in (None, 0):
        raise DeviceError(f"{str(value)!r}: there is one {device.type} device ({device.type} or {device.type}:0)")
    return device
