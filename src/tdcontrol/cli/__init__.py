"""The ``tdcontrol`` command line: :func:`main`, and :data:`COMMANDS`, one module per
subcommand."""

from .main import COMMANDS, main

__all__ = ["main", "COMMANDS"]
