"""Signals while the ``tdcontrol`` command starts: one line, never a traceback.

``import tdcontrol`` takes a second or two (numpy, numba and the compiled kernels), and the
command's own handling of Ctrl-C and SIGTERM (:func:`tdcontrol.cli.main.main`) can only begin
after it. This module is therefore the first thing the package imports. When the process is the
``tdcontrol`` command (its console script, or ``python -m tdcontrol``; never a program that
merely imports the library) it installs handlers at once that end the process with the
command's one line (``tdcontrol: interrupted``, status 130; ``tdcontrol: terminated``, status
143) while the imports run; nothing has been written yet, so there is nothing to clean up.
:func:`tdcontrol.cli.main.main` replaces them while the command runs. A signal the parent
process ignores (``SIG_IGN``, as for a background job) stays ignored.
"""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["PROG", "EXITS", "is_command", "install", "early_handler"]

PROG = "tdcontrol"
#: What each signal prints and the exit status it gives (128 + the signal's number).
EXITS = {signal.SIGINT: ("interrupted", 130), signal.SIGTERM: ("terminated", 143)}
_MODULES = ("tdcontrol", "tdcontrol.cli", "tdcontrol.__main__")
# Interpreter options that take the next word as their argument.
_WITH_ARGUMENT = "XWQ"


def _script_name(path: str) -> str:
    name = os.path.basename(path)
    for suffix in ("-script.pyw", "-script.py", ".exe"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def is_command(orig_argv=None, argv=None) -> bool:
    """Whether this process is the ``tdcontrol`` command: ``python -m tdcontrol ...`` or the
    console script ``tdcontrol`` (from the interpreter's own command line,
    :data:`sys.orig_argv`)."""
    orig = list(getattr(sys, "orig_argv", ()) if orig_argv is None else orig_argv)
    argv = list(sys.argv if argv is None else argv)
    words = iter(orig[1:])
    for word in words:
        if word == "-" or not word.startswith("-"):
            break  # standard input or the script (the console script)
        if word.startswith("--"):
            continue  # --version and the like; none takes an argument that starts a program
        for i, letter in enumerate(word[1:], 1):  # grouped flags: -Im tdcontrol, -OO
            if letter in "mc":
                rest = word[i + 1:] or next(words, "")
                return letter == "m" and rest in _MODULES
            if letter in _WITH_ARGUMENT:
                if not word[i + 1:]:
                    next(words, None)
                break
    return bool(argv) and _script_name(argv[0]) == PROG


def early_handler(signum, frame):  # noqa: ARG001 - the signal module's signature
    """End the process with the command's one line for ``signum``."""
    word, status = EXITS.get(signum, ("interrupted", 128 + int(signum)))
    try:
        os.write(2, f"\n{PROG}: {word}\n".encode())
    except OSError:
        pass
    os._exit(status)


def install() -> None:
    """Install :func:`early_handler` for SIGINT and SIGTERM (main thread only), leaving a
    signal that is ignored ignored."""
    for signum in EXITS:
        try:
            if signal.getsignal(signum) is not signal.SIG_IGN:
                signal.signal(signum, early_handler)
        except (ValueError, OSError):  # not the main thread, or not supported here
            pass


if is_command():
    install()
