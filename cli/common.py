"""Helpers shared by the CLI commands: one console, one-line errors, argument checks Typer has no option for."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import NoReturn, Optional

import typer
from rich.console import Console
from rich.markup import escape

# Outside a terminal (CI, pipes) rich would wrap tables at 80 columns; use a wider fallback.
_width = shutil.get_terminal_size((140, 24)).columns
console = Console(width=_width)
err_console = Console(stderr=True, width=_width)


def note(line: str) -> None:
    """A line the user should read that is no error (a leftover the command did not touch)."""
    from rich.markup import escape

    err_console.print(f"[yellow]note:[/] {escape(line)}", highlight=False, soft_wrap=True)


def fail(message: str, code: int = 1) -> NoReturn:
    """Print a one-line error (no traceback) and exit non-zero. The message is plain text: a ``[lo, hi]``
    in it, or a file name with brackets, is printed as it is, not read as rich markup."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def command_line() -> str:
    """The full command line, recorded in outputs (`created_by`)."""
    from egoflow.cli.outputs import shown

    return " ".join(shown(arg) for arg in sys.argv)  # UTF-8 text for any file name


def checkpoint_path(value: Optional[str]) -> Optional[str | Path]:
    """A CHECKPOINT argument: an existing file, or ``pretrained:NAME`` (a model shipped in the package),
    passed on as it is: the checkpoint reader resolves the name."""
    if value is None:
        return None
    from egoflow.pretrained import catalogue
    from egoflow.base.input_files import file_problem

    if value.startswith(catalogue.PREFIX):
        try:
            catalogue.get(value[len(catalogue.PREFIX):])
        except catalogue.PretrainedError as err:
            raise typer.BadParameter(str(err)) from None
        return value
    path = Path(value)
    problem = file_problem(path)
    if problem:
        raise typer.BadParameter(f"{value}: {problem} (or give pretrained:NAME; see `egoflow pretrained`)")
    return path


def compression_name(text: Optional[str]) -> Optional[str]:
    """``--compression``: checked by the store's own parser (none, lzf, gzip or gzip1..9, optionally +shuffle)."""
    if text is None:
        return None
    from egoflow.data_prep.store.compression import parse_compression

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


def _iteration_bound(lowest: int):
    def check(value: Optional[int]) -> Optional[int]:
        from egoflow.models.config import MAX_ITERS  # late: the models package pulls in torch

        if value is not None and not lowest <= value <= MAX_ITERS:
            raise typer.BadParameter(f"{value}: expected {lowest} to {MAX_ITERS} pose refinement steps")
        return value
    return check


# ``--iters`` of ``predict`` (0: no refinement) and every other K option (``view``, ``import-checkpoint``),
# held to the bound the configuration schema holds K to, so no K option reaches the schema as a file error.
iteration_count = _iteration_bound(0)
refinement_count = _iteration_bound(1)


def check_config_options(sections: dict[str, dict], option_of_key: dict[str, str]) -> None:
    """Each option alone against the configuration schema, so a bad value names its option and exits 2
    before any work (the same value from a --config file is that file's problem, exit 1).

    ``sections``: ``{"train" | "data" | "model": {key: value or None}}``; ``option_of_key`` names the options
    that are not their key with dashes (``num_points``: ``--points``)."""
    from egoflow.base.errors import ConfigError
    from egoflow.training.config import validate_run_config

    for section, values in sections.items():
        for key, given in values.items():
            if given is None:
                continue
            raw = {} if section == "model" else {section: {key: given}}
            try:
                validate_run_config(raw, "command line", {key: given} if section == "model" else None)
            except ConfigError as err:
                message = str(err).removeprefix(f"command line: {section}.{key}: ")
                option = option_of_key.get(key, "--" + key.replace("_", "-"))
                raise typer.BadParameter(message, param_hint=f"'{option}'") from None


def seed_number(value: Optional[int]) -> Optional[int]:
    """``--seed``: within the range every seed is held to (0 to 2**32 - 1)."""
    from egoflow.base.schema import MAX_SEED

    if value is not None and not 0 <= value <= MAX_SEED:
        raise typer.BadParameter(f"{value}: expected a seed from 0 to {MAX_SEED}")
    return value


def parse_points(text: str) -> Optional[int]:
    """``--points``: a positive count, or ``all`` (every point: None)."""
    if text.strip().lower() == "all":
        return None
    if not text.strip().isdigit() or int(text) < 1:
        raise typer.BadParameter(f"{text!r}: expected a positive number of points or 'all'")
    return int(text)


def _refuse_file_ancestor(path: Path) -> None:
    for folder in path.parents:
        if folder.exists() and not folder.is_dir():
            raise typer.BadParameter(f"{path}: {folder} is a file, not a folder")


def output_folder(value: Optional[Path]) -> Optional[Path]:
    """An ``--out`` folder: it may not exist yet, but it (and every folder above it) is no file."""
    if value is not None:
        if value.exists() and not value.is_dir():
            raise typer.BadParameter(f"{value}: is a file, not a folder")
        _refuse_file_ancestor(value)
    return value


def output_file(value: Optional[Path]) -> Optional[Path]:
    """An ``--out`` file: it may not exist yet, but it is no folder and its folders are no files."""
    if value is not None:
        if value.is_dir():
            raise typer.BadParameter(f"{value}: is a folder, not a file")
        _refuse_file_ancestor(value)
    return value


def torch_device(value: str) -> str:
    """``--device``: a torch device this machine has (cpu, cuda, cuda:1, mps), refused before any work."""
    from egoflow.devices import DeviceError, check_device

    try:
        check_device(value)
    except DeviceError as err:
        raise typer.BadParameter(str(err)) from None
    return value


def check_precision_option(precision: Optional[str], device_type: Optional[str]) -> None:
    """``--precision``: one the device (a torch device type; None: unknown) cannot run is refused before
    any work."""
    if precision is None or device_type is None:
        return
    from egoflow.precision import precision_problem

    problem = precision_problem(precision, device_type)
    if problem is not None:
        raise typer.BadParameter(problem, param_hint="'--precision'")


def preset(kind: str):
    """A callback for an option naming a preset of ``configs/<kind>/`` or a YAML file: an unknown name
    or a missing file is refused before any work (the file's content is checked when it is read)."""
    def check(value: Optional[str]) -> Optional[str]:
        if value is None:
            return None
        from egoflow.base.input_files import file_problem
        from egoflow.base.presets import EXPERIMENTS, experiment_name, has_preset, preset_source, unknown_preset

        if preset_source(kind, value) == value:  # a path
            problem = file_problem(value)
            if problem:
                raise typer.BadParameter(f"{value}: {problem}")
        elif not has_preset(kind, value):
            raise typer.BadParameter(unknown_preset(kind, value))
        elif kind == EXPERIMENTS and experiment_name(value) != value:
            typer.echo(f"note: experiment {value!r} is {experiment_name(value)!r} (configs/aliases.yaml)", err=True)
        return value
    return check


def check_trainer_flags(accelerator: str, strategy: str) -> None:
    """The names Lightning knows, checked before any work (its Trainer would refuse them with a traceback)."""
    from lightning.pytorch.accelerators import AcceleratorRegistry
    from lightning.pytorch.strategies import StrategyRegistry

    accelerators = ["auto", "gpu", *sorted(AcceleratorRegistry.available_accelerators())]
    if accelerator not in accelerators:
        raise typer.BadParameter(f"{accelerator!r} is not one of {', '.join(accelerators)}",
                                 param_hint="'--accelerator'")
    strategies = ["auto", *StrategyRegistry.available_strategies()]
    if strategy.lower() not in strategies:
        raise typer.BadParameter(f"{strategy!r} is not one of {', '.join(strategies)}", param_hint="'--strategy'")
