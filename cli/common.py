"""Helpers shared by the CLI commands: one console, one-line errors, argument checks Typer has no option for."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import NoReturn, Optional

import typer
from rich.console import Console

# Outside a terminal (CI, pipes) rich would wrap tables at 80 columns; use a wider fallback.
_width = shutil.get_terminal_size((140, 24)).columns
console = Console(width=_width)
err_console = Console(stderr=True, width=_width)


def fail(message: str, code: int = 1) -> NoReturn:
    """Print a one-line error (no traceback) and exit non-zero."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def command_line() -> str:
    """The full command line, recorded in outputs (`created_by`)."""
    return " ".join(sys.argv)


def checkpoint_path(value: Optional[str]) -> Optional[str | Path]:
    """A CHECKPOINT argument: an existing file, or ``pretrained:NAME`` (a model shipped in the package),
    passed on as it is: the checkpoint reader resolves the name."""
    if value is None:
        return None
    from egoflow import pretrained

    if value.startswith(pretrained.PREFIX):
        return value
    path = Path(value)
    if not path.is_file():
        raise typer.BadParameter(f"{value}: no such file (or give pretrained:NAME; see `egoflow pretrained`)")
    return path


def compression_name(text: Optional[str]) -> Optional[str]:
    """``--compression``: checked by the store's own parser (none, lzf, gzip or gzip1..9, optionally +shuffle)."""
    if text is None:
        return None
    from data_prep.store import parse_compression

    try:
        parse_compression(text)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    return text


def positive(value: Optional[float]) -> Optional[float]:
    """A number option that must be > 0 (Typer's ``min`` allows the bound itself)."""
    if value is not None and not value > 0:
        raise typer.BadParameter(f"must be a positive number, got {value:g}")
    return value


def parse_points(text: str) -> Optional[int]:
    """``--points``: a positive count, or ``all`` (every point: None)."""
    if text.strip().lower() == "all":
        return None
    if not text.strip().isdigit() or int(text) < 1:
        raise typer.BadParameter(f"{text!r}: expected a positive number of points or 'all'")
    return int(text)
