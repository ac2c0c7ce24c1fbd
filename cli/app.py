"""The Typer application: `egoflow --help` lists every command."""

from __future__ import annotations

import sys
from typing import Optional

import typer
from typer.core import TyperGroup

from egoflow.base.errors import EgoflowError
from egoflow.cli.common import fail
from egoflow import __version__
from egoflow.allocator import keep_freed_memory_if_asked

from egoflow.cli.commands import (
    bench,
    check_learning,
    demo,
    fit,
    import_checkpoint,
    prep_check,
    prep_flyingthings,
    prep_hplflownet,
    prep_kitti,
    predict,
    prep_synthetic,
    pretrained,
    test,
    view,
)


class _Commands(TyperGroup):
    """The one place where an EgoflowError (bad input, configuration, checkpoint; its message names the
    file and the problem) becomes one line and exit status 1. A bad parameter (Typer's own checks of paths,
    numbers and choices) exits 2 in click's plain form, whose error line a long path does not wrap, as
    Typer's 80-column box would."""

    def invoke(self, ctx: typer.Context):
        try:
            return super().invoke(ctx)
        except EgoflowError as err:
            fail(str(err))
        except typer.BadParameter as err:
            err.show()
            raise typer.Exit(err.exit_code) from None


app = typer.Typer(
    cls=_Commands,
    name="egoflow",
    help="Scene flow as ego-motion plus non-rigid residual flow (Tishchenko et al., 3DV 2020).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
prep_app = typer.Typer(help="Convert raw datasets into HDF5 point-cloud pairs, or check such a file.",
                       no_args_is_help=True)
app.add_typer(prep_app, name="prep")

prep_app.command("flyingthings", help="FlyingThings3D subset + camera data -> HDF5 pairs with poses.")(
    prep_flyingthings.main)
prep_app.command("kitti", help="KITTI Scene Flow 2015 -> HDF5 pairs, ground removed, ego-motion estimated.")(
    prep_kitti.main)
prep_app.command("hplflownet", help="HPLFlowNet's preprocessed FlyingThings3D / KITTI folders -> HDF5 pairs.")(
    prep_hplflownet.main)
prep_app.command("synthetic", help="Render a synthetic scene set (HDF5 pairs, or a raw-format tree).")(
    prep_synthetic.main)
prep_app.command("check", help="Validate an HDF5 pair file and summarise it.")(prep_check.main)

app.command("fit", help="Train the decomposed-flow model (full / hybrid / self-supervised).")(fit.main)
app.command("check-learning", help="Train on a few pairs and score them against zero motion: does it learn?")(
    check_learning.main)
app.command("test", help="Evaluate a checkpoint with the paper's metrics.")(test.main)
app.command("predict", help="Scene flow, ego-motion and non-rigid flow for your own pair of clouds.")(predict.main)
app.command("view", help="Interactive HTML pages of evaluated pairs: clouds, predicted flow, metrics, ego-motion.")(
    view.main)
app.command("demo", help="Generate synthetic data, train a tiny model briefly, evaluate it.")(demo.main)
app.command("bench", help="Run a benchmark (lattice, bcl, ...) against its baseline.")(bench.main)
app.command("pretrained", help="List the models shipped inside the package (pretrained:NAME).")(pretrained.main)
app.command("import-checkpoint", help="Map a published HPLFlowNet / paper checkpoint onto egoflow.")(
    import_checkpoint.main)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"egoflow {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Optional[bool] = typer.Option(None, "--version", callback=_version, is_eager=True,
                                           help="Print the version and exit."),
) -> None:
    keep_freed_memory_if_asked()  # only with EGOFLOW_CPU_ALLOCATOR=keep: once per process, before any work


def main() -> None:
    # a file name that is not UTF-8 prints as escapes rather than ending the command after its work
    sys.stdout.reconfigure(errors="backslashreplace")
    app()


if __name__ == "__main__":
    main()
