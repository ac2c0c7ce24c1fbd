"""Safe checkpoint loading: the one function every checkpoint read in egoflow goes through; and the one
every checkpoint write goes through (:func:`save_checkpoint`, whole or not at all).

``torch.load`` with ``weights_only=True`` unpickles only tensors, containers and plain values, so a
downloaded checkpoint cannot run code. Our own checkpoints (Lightning's ``.ckpt`` with optimiser, loop and
callback state, and those of ``import-checkpoint``) need nothing more: measured with Lightning 2.6 /
torch 2.13 on ``fit`` runs with and without validation, ``--max-minutes`` and bf16, so no extra safe
globals are registered. A file that needs arbitrary unpickling is refused unless the caller trusts it
(``--trust-checkpoint``).
"""

from __future__ import annotations

import os
import pickle
import re
import tempfile
from pathlib import Path
from typing import Any

import torch

from egoflow.base.errors import EgoflowError
from egoflow.base.input_files import file_problem
from egoflow.pretrained import catalogue

# what torch.load raises for a file that is not a readable checkpoint (empty, truncated, text, a
# trusted pickle naming a class that no longer exists); anything else is a bug and keeps its traceback
_UNREADABLE = (pickle.UnpicklingError, RuntimeError, EOFError, KeyError, ValueError, OSError, ImportError,
               AttributeError)


class CheckpointError(EgoflowError, ValueError):
    """A checkpoint that is missing, unreadable, unsafe, foreign or does not fit the model; names the file."""


def save_checkpoint(checkpoint: dict, path: str | os.PathLike) -> None:
    """``torch.save`` into a temporary file in ``path``'s own folder, synced, then renamed over ``path``: a
    crash or a kill leaves the earlier file whole. The folder matters: a temporary file elsewhere (another
    file system) cannot be renamed into place, only copied, which rewrites ``path`` in place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp's 0600 would hide the checkpoint from the other users a plain torch.save lets read it
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as file:
            torch.save(checkpoint, file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)  # reading the mask means setting it; set it straight back
    os.umask(mask)
    return mask


def load_checkpoint(path: str | os.PathLike, map_location: Any = "cpu", trust: bool = False) -> dict:
    """The checkpoint at ``path`` as a dict. ``trust=True`` allows arbitrary pickled objects
    (``weights_only=False``): only for files whose origin you trust. ``pretrained:NAME`` names a shipped model."""
    if not isinstance(path, (str, os.PathLike)):
        raise CheckpointError(f"checkpoint {path!r}: expected a file path or pretrained:NAME, "
                              f"not a {type(path).__name__}")
    path = catalogue.resolve(path)
    problem = file_problem(path)
    if problem:
        raise CheckpointError(f"{path}: {'no such checkpoint file' if problem == 'no such file' else problem}")
    with open(path, "rb") as file:
        head = file.read(4)
    # torch's own error for another kind of file is a bare KeyError or EOFError
    if not head:
        raise CheckpointError(f"{path}: not a readable torch checkpoint (an empty file)")
    if not head.startswith((b"PK\x03\x04", b"\x80")):
        raise CheckpointError(f"{path}: not a readable torch checkpoint (neither a zip archive nor a pickle)")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=not trust)
    except _UNREADABLE as exc:
        raise CheckpointError(_describe(path, exc, trust)) from exc
    if not isinstance(payload, dict):
        raise CheckpointError(f"{path}: not a checkpoint (holds a {type(payload).__name__}, not a dict)")
    return payload


def _describe(path: Path, exc: BaseException, trust: bool) -> str:
    # torch wraps the weights-only unpickler's own one-line reason in a long generic paragraph
    reason = str(exc.__context__ if isinstance(exc, pickle.UnpicklingError) and exc.__context__ else exc)
    reason = " ".join(reason.split()).split(". ")[0]
    unsafe = None if trust else re.search(r"GLOBAL (\S+)", reason)
    if unsafe:
        return (f"{path}: refused: the checkpoint needs arbitrary unpickling (it references "
                f"{unsafe.group(1).rstrip('.')}), which could run code; if you trust its origin, pass "
                f"--trust-checkpoint")
    return f"{path}: not a readable torch checkpoint ({type(exc).__name__}{': ' * bool(reason)}{reason[:160]})"


def check_weights_fit(module: torch.nn.Module, state: dict, path: Path, what: str) -> None:
    """Every tensor of ``state`` has its place in ``module`` and the shape there, none is missing, and every
    value is finite: a NaN weight (a diverged run, a damaged file) would only show later as NaN metrics."""
    own = module.state_dict()
    problems = [f"missing {k}" for k in own if k not in state]
    problems += [f"unexpected {k}" for k in state if k not in own]
    problems += [f"{k}: {tuple(v.shape)} in the file, {tuple(own[k].shape)} in the model" for k, v in state.items()
                 if k in own and isinstance(v, torch.Tensor) and v.shape != own[k].shape]
    if problems:
        raise CheckpointError(f"{path}: weights do not fit {what}: " + "; ".join(problems[:8])
                              + (f" (+{len(problems) - 8} more)" if len(problems) > 8 else ""))
    bad = [k for k, v in state.items()
           if isinstance(v, torch.Tensor) and v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise CheckpointError(f"{path}: {len(bad)} weight tensor(s) hold NaN or infinite values ("
                              + ", ".join(bad[:4]) + (", ..." if len(bad) > 4 else "")
                              + "): the run that saved it diverged, or the file is damaged")
