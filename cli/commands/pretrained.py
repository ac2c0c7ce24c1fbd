"""`egoflow pretrained`: the models shipped inside the package."""

from __future__ import annotations

import typer
from rich.table import Table

from cli.common import console


def main(names_only: bool = typer.Option(False, "--names", help="Only the names, one per line.")) -> None:
    from egoflow import pretrained
    from egoflow.metric_labels import METRIC_LABELS

    if names_only:
        for name in pretrained.names():
            typer.echo(name)
        return
    table = Table(title="shipped models (use as pretrained:NAME wherever a checkpoint is asked for)")
    for column in ("name", "model", "trained on", "evaluated on", "points", *METRIC_LABELS.values()):
        table.add_column(column, overflow="fold")
    for name in pretrained.names():
        card = pretrained.get(name).card
        m = card.get("metrics", {})
        points = card.get("protocol", {}).get("points")
        table.add_row(name, card.get("model", "?"), card.get("trained_on", "?"), card.get("evaluated_on", "?"),
                      "all" if points is None else str(points), *[f"{m[k]:.4f}" if k in m else "-" for k in METRIC_LABELS])
    console.print(table)
