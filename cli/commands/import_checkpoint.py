"""`egoflow import-checkpoint SRC.pth.tar OUT.ckpt`: a published reference checkpoint -> ours."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from egoflow.cli.choices import Variant, value
from egoflow.cli.common import console, output_file, preset, refinement_count
from egoflow.cli.outputs import Output, check_outputs, shown


def main(
    source: Path = typer.Argument(..., exists=True, dir_okay=False,
                                  help="Reference checkpoint (.pth.tar, a dict with 'state_dict'; keys with or "
                                       "without the DataParallel 'module.' prefix)."),
    output: Path = typer.Argument(..., dir_okay=False, callback=output_file,
                                  help="Where to write our checkpoint (state_dict + egoflow_config)."),
    model: str = typer.Option("paper", callback=preset("model"), help="Model preset (paper, w8, small, tiny) or a model YAML path: the widths."),
    variant: Optional[Variant] = typer.Option(None, help="total (HPLFlowNet alone) or decomposed (with "
                                                         "pose_net.*); default: what the checkpoint holds."),
    iters_train: Optional[int] = typer.Option(None, callback=refinement_count, help="Pose iterations K for training (default: preset)."),
    iters_eval: Optional[int] = typer.Option(None, callback=refinement_count, help="Pose iterations K at inference (default: preset)."),
    trust_checkpoint: bool = typer.Option(False, "--trust-checkpoint", "--trusted",
                                          help="Allow arbitrary pickled objects in SOURCE (only for files you "
                                               "trust: unpickling can run code)."),
) -> None:
    from egoflow.published_import import import_published

    check_outputs([Output("OUTPUT", output)], [source, model if model.endswith((".yaml", ".yml")) else None])

    net, cfg, mapped = import_published(source, output, model, variant=value(variant), iters_train=iters_train,
                                        iters_eval=iters_eval, trusted=trust_checkpoint)
    count = sum(p.numel() for p in net.parameters())
    console.print(f"wrote {shown(output)}: {cfg.name} widths, variant {cfg.variant}, {count:,} parameters "
                  f"({mapped} reference tensors mapped)")
