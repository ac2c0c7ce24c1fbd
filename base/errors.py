"""The one base class of every error egoflow reports to a user as a single line.

Torch-free on purpose: ``cli/app.py`` catches :class:`EgoflowError` around every command, and the
``prep`` commands must start without importing torch.
"""

from __future__ import annotations


class EgoflowError(Exception):
    """Bad input, configuration or state that the user can fix. ``str(err)`` is one line naming the file
    (or option) and the problem; the CLI prints it without a traceback and exits 1."""
