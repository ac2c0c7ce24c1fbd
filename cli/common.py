"""Helpers shared by the CLI commands: one console, one-line errors, not-yet-built commands."""

from __future__ import annotations

import sys
from typing import NoReturn

import typer
from rich.console import Console

console = Console()
err_console = Console(stderr=True)


def fail(message: str, code: int = 1) -> NoReturn:
    """Print a one-line error (no traceback) and exit non-zero."""
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def not_available(command: str) -> NoReturn:
    """Commands whose implementation has not landed say so honestly and exit 2."""
    err_console.print(f"`egoflow {command}` is not available yet in this version.")
    raise typer.Exit(2)


def command_line() -> str:
    """The full command line, recorded in outputs (`created_by`)."""
    return " ".join(sys.argv)
