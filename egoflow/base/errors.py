"""The error types egoflow reports to a user as a single line: the one base class, and bad configuration.

Torch-free on purpose: ``cli/app.py`` catches :class:`EgoflowError` around every command, and the
``prep`` commands must start without importing torch.
"""

from __future__ import annotations


class EgoflowError(Exception):
    """Bad input, configuration or state that the user can fix. ``str(err)`` is one line naming the file
    (or option) and the problem; the CLI prints it without a traceback and exits 1."""


class ConfigError(EgoflowError, ValueError):
    """A preset that does not exist or a configuration that cannot be used; the message names it.

    Also a ValueError, so callers that validate other input alongside (lattice scale tables) catch both."""
