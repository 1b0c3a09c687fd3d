"""The ``tdcontrol`` command: one module per subcommand, one error and exit-status policy.

Subcommands are listed in :data:`COMMANDS`; each module of this package gives one
:class:`~tdcontrol.cli._common.Command` (its arguments and what it runs). Every error of every
subcommand ends here: bad input is one line ``tdcontrol: error: ...`` on stderr and exit
status 2, the full traceback only with ``--debug`` (before or after the subcommand's name).

Exit status: 0 success; 1 a simulation diverged (its artefacts are still written), a strict
check failed (``check-mbar --strict``) or an internal error; 2 bad arguments or input files;
130 interrupted; 143 terminated (SIGTERM, after removing the temporary files of the writes in
progress).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import warnings
from pathlib import Path

from .. import _cli_signals
from .._version import __version__
from ..errors import TdcontrolError
from . import (
    bench,
    check_mbar,
    completion,
    design,
    export_c,
    reproduce,
    robustness,
    rt_check,
    run,
    sweep,
    tune,
)
from ._common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
    EXIT_USAGE,
    PROG,
    Command,
    HelpFormatter,
    Parser,
    UsageError,
    add_common,
)

__all__ = ["main", "COMMANDS", "Command", "PROG"]

COMMANDS = (reproduce.COMMAND, run.COMMAND, check_mbar.COMMAND, design.COMMAND, bench.COMMAND,
            tune.COMMAND, sweep.COMMAND, robustness.COMMAND, export_c.COMMAND, rt_check.COMMAND,
            completion.COMMAND)


def _build_parser() -> tuple[Parser, dict]:
    """The parser of ``tdcontrol`` and, by name, the parser of each subcommand."""
    parser = Parser(prog=PROG, description="Model-free trajectory tracking control of robot "
                    "manipulators: the paper's study, custom runs and benchmarks.",
                    epilog="Exit status: 0 success, 1 a simulation diverged (its artefacts "
                           "are still written) or a strict check failed (check-mbar "
                           "--strict), 2 bad arguments or input files, 130 interrupted, "
                           "143 terminated.",
                    allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    subparsers = {}
    for cmd in COMMANDS:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description,
                           allow_abbrev=False, formatter_class=HelpFormatter)
        cmd.configure(p)
        add_common(p, cmd.computes)
        subparsers[cmd.name] = p
    # For the commands that describe the command line itself (completion).
    parser.set_defaults(_parsers=(parser, subparsers))
    return parser, subparsers


def _one_line(message: str) -> str:
    return " ".join(str(message).split())


def _describe(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"cannot access {exc.filename}: {exc.strerror or exc}"
    return str(exc)


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the command unwinds as for Ctrl-C: open
    atomic writes remove their temporary files, and the exit status is 143 (128 + 15).
    A BaseException, like KeyboardInterrupt, so that no ``except Exception`` swallows it."""


def _terminate(signum, frame):
    raise Terminated


@contextlib.contextmanager
def _sigterm_unwinds():
    """SIGTERM raises :class:`Terminated` while the command runs (main thread only: Python
    installs handlers nowhere else), the previous handler again afterwards. SIGINT raises
    KeyboardInterrupt as usual: the start-up handler of :mod:`tdcontrol._cli_signals` (which
    ends the process during the imports) gives way to Python's own for the run."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminate)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is _cli_signals.early_handler:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        if previous_int is _cli_signals.early_handler:
            signal.signal(signal.SIGINT, previous_int)


_PACKAGE = str(Path(__file__).resolve().parents[1])


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """``warnings.showwarning`` of the command: one line ``tdcontrol: warning: ...`` on
    standard error, without the source path and line Python shows; tdcontrol's own notices
    (UserWarning) as their text alone, any other warning with its category."""
    text = _one_line(message)
    own = str(Path(filename).resolve()).startswith(_PACKAGE) if filename else False
    if not (own and category is UserWarning):
        text = f"{category.__name__}: {text}"
    try:
        print(f"{PROG}: warning: {text}", file=file if file is not None else sys.stderr)
    except (OSError, ValueError):  # a closed stream: nothing to tell it to
        pass


@contextlib.contextmanager
def _warnings_as_lines(debug: bool):
    """Warnings shown while the command runs are one clean line each (Python's form, with
    the path and the source line, with ``--debug``)."""
    if debug:
        yield
        return
    previous = warnings.showwarning
    warnings.showwarning = _one_line_warning
    try:
        yield
    finally:
        warnings.showwarning = previous


def main(argv: list[str] | None = None) -> int:
    """Run the ``tdcontrol`` command line with ``argv`` (default ``sys.argv[1:]``).

    Returns:
        The exit status (see the module docstring).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    # --debug anywhere on the line, so that an error while parsing can show its traceback too.
    debug = "--debug" in argv
    with _sigterm_unwinds(), _warnings_as_lines(debug):
        return _main(argv, debug)


def _main(argv: list[str], debug: bool) -> int:
    command = None  # the subcommand, once parsed: a usage error points to its help
    try:
        parser, subparsers = _build_parser()
        args, extra = parser.parse_known_args(argv)
        command = args.command
        if extra:  # reported by the subcommand, so that the message points to its help
            (subparsers.get(args.command) or parser).error(
                f"unrecognized arguments: {' '.join(extra)}")
        if args.command is None:
            raise UsageError("a command is required: "
                             + ", ".join(c.name for c in COMMANDS) + f" (see '{PROG} --help')")
        cmd = next(c for c in COMMANDS if c.name == args.command)
        return cmd.run(args)
    except SystemExit as exc:  # --help, --version
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated:
        print(f"\n{PROG}: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except Exception as exc:
        return _error_status(exc, command, debug)


def _interrupt_behind(exc: BaseException) -> BaseException | None:
    """The Ctrl-C or SIGTERM that ``exc`` was raised while unwinding, if any: a library's
    clean-up can fail on the half-done state the interrupt left (a zip file closed with a
    member still open) and replace it with an error of its own."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, KeyboardInterrupt | Terminated):
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def _error_status(exc: Exception, command: str | None, debug: bool) -> int:
    """Print the one line of an error and return its exit status (module docstring)."""
    interrupt = _interrupt_behind(exc)
    if interrupt is not None:
        terminated = isinstance(interrupt, Terminated)
        print(f"\n{PROG}: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
    if isinstance(exc, UsageError | TdcontrolError | OSError):
        if debug:
            raise exc
        text = _one_line(_describe(exc))
        if isinstance(exc, UsageError) and command and "--help')" not in text:
            text += f" (see '{PROG} {command} --help')"
        print(f"{PROG}: error: {text}", file=sys.stderr)
        return EXIT_USAGE
    if debug:  # a bug: say so on one line, the traceback with --debug
        raise exc
    print(f"{PROG}: error: internal error: {type(exc).__name__}: {_one_line(exc)} "
          f"(run with --debug for the traceback)", file=sys.stderr)
    return EXIT_DIVERGED
