"""`egoflow import-checkpoint SRC.pth.tar OUT.ckpt`: a published reference checkpoint -> ours."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cli.common import console, fail


def main(
    source: Path = typer.Argument(..., help="Reference checkpoint (.pth.tar, a dict with 'state_dict'; "
                                            "keys with or without the DataParallel 'module.' prefix)."),
    output: Path = typer.Argument(..., help="Where to write our checkpoint (state_dict + egoflow_config)."),
    model: str = typer.Option("paper", help="Model preset (paper, w8, tiny) or a model YAML path: the widths."),
    variant: Optional[str] = typer.Option(None, help="total (HPLFlowNet alone) or decomposed (with pose_net.*); "
                                                     "default: what the checkpoint holds."),
    iters_train: Optional[int] = typer.Option(None, min=1, help="Pose iterations K for training (default: preset)."),
    iters_eval: Optional[int] = typer.Option(None, min=1, help="Pose iterations K at inference (default: preset)."),
    trusted: bool = typer.Option(False, help="Allow arbitrary pickled objects in SRC (only for files you trust)."),
) -> None:
    from egoflow.checkpoint_import import (CheckpointImportError, import_checkpoint, read_reference_checkpoint,
                                           resolve_variant)
    from egoflow.config import ConfigError, load_model_config

    if variant not in (None, "total", "decomposed"):
        fail(f"--variant must be 'total' or 'decomposed', got {variant!r}")
    if output.exists() and output.resolve() == source.resolve():
        fail(f"{output}: refusing to overwrite the source checkpoint")
    try:
        sd = read_reference_checkpoint(source, trusted=trusted)
        found = resolve_variant(sd, variant, str(source))
        cfg = load_model_config(model, variant=found, iters_train=iters_train, iters_eval=iters_eval)
        net = import_checkpoint(source, output, cfg, state_dict=sd)
    except (CheckpointImportError, ConfigError, FileNotFoundError, ValueError) as exc:
        fail(str(exc))
    count = sum(p.numel() for p in net.parameters())
    console.print(f"wrote {output}: {cfg.name} widths, variant {cfg.variant}, {count:,} parameters "
                  f"({len(sd)} reference tensors mapped)")
