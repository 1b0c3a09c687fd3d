"""What every subcommand of ``tdcontrol`` shares: the parser whose errors are one line, the
argument types, the progress display, tables, and the exit statuses.

Exit status: 0 success; 1 a simulation diverged (its artefacts are still written), a strict
check failed or an internal error; 2 bad arguments or input files (one line
``tdcontrol: error: ...`` on stderr, no traceback unless ``--debug``); 130 interrupted; 143
terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .._progress import ProgressBar

PROG = "tdcontrol"
EXIT_OK, EXIT_DIVERGED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_TERMINATED = 143  # 128 + SIGTERM
#: A check asked to be strict failed (``check-mbar --strict``): the status of a diverged run.
EXIT_FAILED = EXIT_DIVERGED


class UsageError(Exception):
    """A bad command line; becomes one error line and exit status 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line pointing to the (sub)command's help."""

    def error(self, message):
        raise UsageError(f"{message} (see '{self.prog} --help')")


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help unless the help already says its default
    or there is none to tell (None, a flag, an empty list of a repeatable option)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text or action.default in (None, False, argparse.SUPPRESS)
                or action.default == [] or not action.option_strings):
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
        computes: whether it computes something; every such command takes ``--quiet`` and
            ``--json`` (added by :func:`add_common`) and honours them through :func:`say`
            and :func:`emit`.
    """

    name: str
    help: str
    description: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    computes: bool = True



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


def add_common(parser: argparse.ArgumentParser, computes: bool = True) -> None:
    """The options every subcommand shares: ``--debug``; and, for a command that computes,
    ``--quiet`` (no progress display, no text on standard output) and ``--json`` (one JSON
    document on standard output, nothing else there). An option the command declared itself
    is left as it is."""
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback of an error")
    if not computes:
        return
    have = parser._option_string_actions  # noqa: SLF001 - argparse has no public lookup
    if "--quiet" not in have:
        parser.add_argument("--quiet", action="store_true",
                            help="no progress display and no text on standard output")
    if "--no-progress" not in have:
        # What older versions of reproduce and sweep took: no progress display, text kept.
        parser.add_argument("--no-progress", action="store_true", help=argparse.SUPPRESS)
    if "--json" not in have:
        parser.add_argument("--json", action="store_true",
                            help="print one JSON document on standard output instead of text")


def say(args, *values, file=None, **kwargs) -> None:
    """``print`` for a command's text: silent with ``--quiet`` or ``--json`` (so that standard
    output holds only the JSON document); text for another stream (warnings on standard
    error) is always printed."""
    if file is None and (getattr(args, "quiet", False) or getattr(args, "json", False)):
        return
    print(*values, file=file, **kwargs)


def emit(args, document: dict) -> None:
    """Print ``document`` as the one JSON document of a command run with ``--json``; NaN and
    infinities become null (strict JSON has neither), arrays lists, paths strings."""
    if getattr(args, "json", False):
        import json

        print(json.dumps(_jsonable(document), indent=2, allow_nan=False))


def finish_run(args, result, out, metrics: dict, **what) -> int:
    """The end of ``tdcontrol run``: its ``--json`` document (:func:`emit`: the command, the
    output folder ``out``, ``what`` (the case's label or the scenario, the controller), the
    run's status and message and its ``metrics``), a warning on standard error if ``result``
    diverged, and the exit status (``EXIT_DIVERGED`` or ``EXIT_OK``)."""
    emit(args, {"command": "run", "out": out, **what, "status": result.status,
                "message": result.message, "metrics": metrics})
    if not result.ok:
        print(f"{PROG}: warning: diverged: {result.message}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def _jsonable(value):
    import math
    from pathlib import PurePath

    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(x) for k, x in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, PurePath):
        return str(value)
    return value


def default_out(command: str, what: str | None = None) -> Path:
    """The default output folder of a command: ``tdcontrol-<command>[-<what>]``."""
    return Path(f"tdcontrol-{command}" + (f"-{what}" if what else ""))


def add_formats(parser: argparse.ArgumentParser) -> None:
    from ..plotting import FORMATS

    parser.add_argument("--format", nargs="+", choices=FORMATS, default=["png"],
                        metavar="FMT", dest="formats",
                        help=f"figure formats, any of {', '.join(FORMATS)} (default: png)")


def show_progress(args) -> bool:
    """Whether a long command draws its progress (not with ``--quiet``)."""
    return not (getattr(args, "quiet", False) or getattr(args, "no_progress", False))


def progress(args, unit: str = "runs") -> ProgressBar:
    """The one progress display of every long command (silent with ``--quiet``, and when
    standard error is not a terminal); ``unit``: what it counts, for the rate."""
    return ProgressBar(sys.stderr, enabled=show_progress(args), unit=unit)


def arm(text: str) -> str:
    """An argparse type: an arm by name, one of :data:`tdcontrol.plants.robots.ARMS` (every
    ``--robot`` takes the same list)."""
    from .. import _validate as v
    from ..plants.robots import ARMS

    if text not in ARMS:
        hint = v.closest(text, ARMS)
        raise argparse.ArgumentTypeError(
            f"unknown robot {text!r}; valid: {', '.join(ARMS)}"
            + (f" (did you mean {hint!r}?)" if hint else ""))
    return text


def add_robot(parser: argparse.ArgumentParser, help: str, option: str = "--robot",
              *aliases: str, **kwargs) -> None:
    """``--robot NAME`` (or ``option``, with the other spellings ``aliases``: ``rt-check``'s
    older ``--plant``) with the one list of arms (offered by the shell completion too)."""
    from ..plants.robots import ARMS

    parser.add_argument(option, *aliases, type=arm, choices=ARMS, metavar="NAME", help=help,
                        **kwargs)


def robot_plant(name: str):
    """The plant of ``--robot NAME``: the paper's two-link arm, or the MuJoCo model of a robot
    of the catalogue (:func:`tdcontrol.plants.robots.load`, needs the extra ``robots``)."""
    from ..plants import robots

    if name == robots.TWO_LINK:
        from ..plants import TwoLinkArm

        return TwoLinkArm()
    return robots.load(name)


def robot_joints(name: str) -> int:
    """The joints of the arm ``name`` (without loading its model)."""
    from ..plants import robots

    return 2 if name == robots.TWO_LINK else robots.info(name).n


def model_free_controllers() -> tuple[str, ...]:
    """The names of the TDC family (every registered law that does not need a model): what
    ``design``, ``export-c`` and ``rt-check`` take."""
    from ..controllers.registry import names

    return names(model_free=True)


def exportable_controllers() -> tuple[str, ...]:
    """The controllers ``export-c`` and ``rt-check`` take, in the registry's order: every
    registered controller whose law the C export writes (:data:`tdcontrol.deploy.export_c.
    EXPORTABLE`: the TDC family and the model-free baselines ``pid`` and ``tde-sta``)."""
    from ..controllers.registry import names
    from ..deploy.export_c import EXPORTABLE

    return tuple(n for n in names(comparison=None) if n in EXPORTABLE)


def exportable(text: str) -> str:
    """``--controller`` of ``export-c`` and ``rt-check`` (argparse ``type``): one of
    :func:`exportable_controllers`; a model-based controller of the registry is refused with
    why (it is handed a model, which the C export and the loop check do not carry), any other
    name with the closest valid one."""
    from .. import _validate as v
    from ..controllers import registry

    valid = exportable_controllers()
    if text in valid:
        return text
    if text in registry.CONTROLLERS and registry.is_model_based(text):
        raise argparse.ArgumentTypeError(
            f"{text!r} is model-based (handed a model of the arm), which the C export and "
            f"rt-check do not carry; valid: {', '.join(valid)} (the model-free ones)")
    hint = v.closest(text, valid)
    raise argparse.ArgumentTypeError(
        f"unknown controller {text!r}; valid: {', '.join(valid)}"
        + (f" (did you mean {hint!r}?)" if hint else ""))


def text_table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(f"{h:<{w}}" for h, w in zip(header, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(f"{str(c):<{w}}" for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(out)


def joint_labels(n: int, names=None) -> tuple[str, ...]:
    """What the tables call the ``n`` joints: ``names`` (a plant's ``joint_names``) when they are
    ``n`` non-empty strings, else ``j1`` ... ``jn``."""
    if (names is not None and not isinstance(names, str) and len(names) == n
            and all(isinstance(x, str) and x.strip() for x in names)):
        return tuple(x.strip() for x in names)
    return tuple(f"j{j + 1}" for j in range(n))


def per_joint_header(what: str, unit: str, n: int, names=None) -> str:
    """The header of a column holding one value per joint, in the order of
    :func:`deg_pair`: ``"RMSE j1/j2 [deg]"``, ``"RMSE shoulder/elbow/wrist [deg]"``."""
    return f"{what} {'/'.join(joint_labels(n, names))} [{unit}]"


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
