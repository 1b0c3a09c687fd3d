"""What every subcommand of ``tdcontrol`` shares: the parser whose errors are one line, the
argument types, the progress display, tables, and the exit statuses.

Exit status: 0 success; 1 a simulation diverged (its artefacts are still written) or an
internal error; 2 bad arguments or input files (one line ``tdcontrol: error: ...`` on stderr,
no traceback unless ``--debug``); 130 interrupted; 143 terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass

from .._progress import ProgressBar

PROG = "tdcontrol"
EXIT_OK, EXIT_DIVERGED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


class UsageError(Exception):
    """A bad command line; becomes one error line and exit status 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line pointing to the (sub)command's help."""

    def error(self, message):
        raise UsageError(f"{message} (see '{self.prog} --help')")


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help unless the help already says its default
    or there is none to tell (None, a flag)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text or action.default in (None, False, argparse.SUPPRESS)
                or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


@dataclass(frozen=True)
class Command:
    """One subcommand: a module of this package gives one.

    Attributes:
        name: what the user types.
        help: one line for ``tdcontrol --help``.
        description: the subcommand's ``--help`` text.
        configure: declares the arguments on the subcommand's parser.
        run: ``run(args) -> exit status``.
    """

    name: str
    help: str
    description: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]



def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not value > 0.0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def int_at_least(low: int):
    """An argparse type: a whole number >= ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low:
            raise argparse.ArgumentTypeError(f"must be a whole number >= {low}, got {text!r}")
        return value

    return parse


nonnegative_int = int_at_least(0)
positive_int = int_at_least(1)


def real(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None


def add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback of an error")


def add_formats(parser: argparse.ArgumentParser) -> None:
    from ..plotting import FORMATS

    parser.add_argument("--format", nargs="+", choices=FORMATS, default=["png"],
                        metavar="FMT", dest="formats",
                        help=f"figure formats, any of {', '.join(FORMATS)} (default: png)")


def progress(args) -> ProgressBar:
    """The one progress display of every long command (silent with ``--quiet`` or
    ``--no-progress``, and when standard error is not a terminal)."""
    quiet = getattr(args, "quiet", False) or getattr(args, "no_progress", False)
    return ProgressBar(sys.stderr, enabled=not quiet)


def text_table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(f"{h:<{w}}" for h, w in zip(header, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(f"{str(c):<{w}}" for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(out)


def deg_pair(values) -> str:
    import math

    return " / ".join("n/a" if x is None else f"{math.degrees(x):.4f}" for x in values)


def robot_run_command(args, robot: str, kind: str, controller: str) -> str:
    """The ``tdcontrol run --robot ...`` command line that repeats a robot run."""
    import shlex

    words = ["tdcontrol", "run", "--robot", robot, "--scenario", kind, "--controller",
             controller]
    for item in args.sets:
        words += ["--set", item]
    if args.duration is not None:
        words += ["--duration", f"{args.duration:g}"]
    return " ".join(shlex.quote(w) for w in words)
