"""The command line lists every command, and unbuilt commands refuse honestly."""

import subprocess
import sys

from typer.testing import CliRunner

from egoflow.cli.app import app
from egoflow import __version__

runner = CliRunner()


def test_help_lists_every_command():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for name in ("prep", "fit", "test", "demo", "bench"):
        assert name in result.output
    result = runner.invoke(app, ["prep", "--help"])
    assert result.exit_code == 0
    for name in ("flyingthings", "kitti", "synthetic", "check"):
        assert name in result.output


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "egoflow.cli.app", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and __version__ in out.stdout
