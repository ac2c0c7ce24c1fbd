"""`egoflow pretrained`: the models shipped inside the package."""

from __future__ import annotations

import json

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from egoflow.cli.common import console

TITLE = "shipped models (use as pretrained:NAME wherever a checkpoint is asked for)"


def _size(card: dict) -> str:
    size = card.get("size_bytes")
    return "?" if size is None else f"{size / 2**20:.1f} MiB" if size >= 2**20 else f"{size / 2**10:.0f} KiB"


def _points(card: dict) -> str:
    points = card.get("protocol", {}).get("points")
    return "all" if points is None else str(points)


def _short_table(cards: list[dict]) -> Table:
    """Four columns that fit 80: the long descriptions wrap between words in the one wide column."""
    table = Table(title=TITLE, title_justify="left")
    table.add_column("name", no_wrap=True)
    table.add_column("size", no_wrap=True)
    table.add_column("what it is", ratio=1)
    table.add_column(escape("EPE3D [m]"), no_wrap=True, justify="right")
    for card in cards:
        epe = card.get("metrics", {}).get("EPE3D")
        table.add_row(escape(card["name"]), _size(card), escape(f"{card.get('mode', '?')}: {card.get('model', '?')}"),
                      "-" if epe is None else f"{epe:.3f}\n{_points(card)} pts")
    return table


def _wide_table(cards: list[dict]) -> Table:
    from egoflow.metric_labels import METRIC_LABELS

    table = Table(title=TITLE, title_justify="left")
    for column in ("name", "size", "mode", "model", "trained on", "evaluated on", "points", *METRIC_LABELS.values()):
        table.add_column(escape(column), no_wrap=True)  # "[m]" is a unit, not markup
    for card in cards:
        m = card.get("metrics", {})
        text = [escape(str(card.get(key, "?"))) for key in ("mode", "model", "trained_on", "evaluated_on")]
        table.add_row(escape(card["name"]), _size(card), *text, _points(card),
                      *[f"{m[k]:.4f}" if k in m else "-" for k in METRIC_LABELS])
    return table


def main(names_only: bool = typer.Option(False, "--names", help="Only the names, one per line."),
         wide: bool = typer.Option(False, "--wide", help="Every column: training and evaluation data, every "
                                   "metric (one line per model, as wide as it needs)."),
         as_json: bool = typer.Option(False, "--json", help="Every shipped model's whole card (its NAME.json) "
                                      "as one JSON list.")) -> None:
    from egoflow.pretrained import catalogue

    if sum((names_only, wide, as_json)) > 1:
        raise typer.BadParameter("give at most one of --names, --wide and --json", param_hint="'--wide'")
    if names_only:
        for name in catalogue.names():
            typer.echo(name)
        return
    cards = [{"name": name, **catalogue.get(name).card} for name in catalogue.names()]
    if as_json:
        typer.echo(json.dumps(cards, indent=2))
    elif wide:
        Console(width=10_000, soft_wrap=True).print(_wide_table(cards))  # lines as long as the table is wide
    else:
        console.print(_short_table(cards))
        console.print("every column: egoflow pretrained --wide; whole cards: egoflow pretrained --json",
                      highlight=False)
