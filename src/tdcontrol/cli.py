"""The ``tdcontrol`` command: a thin layer over :mod:`tdcontrol.study` and
:mod:`tdcontrol.config`.

Subcommands are listed in :data:`COMMANDS`; each is one ``_configure_<name>(parser)`` that
declares its arguments and one ``_run_<name>(args) -> int`` that does the work. A
*pass-through* command (``bench``, ``tune``, ``sweep``) hands its raw arguments to another
module's ``main(argv)``.

Exit status: 0 success; 1 a simulation diverged (its artefacts are still written) or an
internal error; 2 bad arguments or input files (one line ``tdcontrol: error: ...`` on stderr,
no traceback unless ``--debug``); 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .errors import MissingDependency, TdcontrolError

__all__ = ["main", "COMMANDS", "Command", "PROG"]

PROG = "tdcontrol"
EXIT_OK, EXIT_DIVERGED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class _UsageError(Exception):
    """A bad command line; becomes one error line and exit status 2."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (argparse prints usage and the message)."""

    def error(self, message):
        raise _UsageError(f"{message} (see '{self.prog} --help')")


@dataclass(frozen=True)
class Command:
    """One subcommand.

    Attributes:
        name: what the user types.
        help: one line for ``tdcontrol --help``.
        description: the subcommand's ``--help`` text.
        configure: declares the arguments on the subcommand's parser (None: pass-through).
        run: ``run(args) -> exit status``; a pass-through command gets the raw ``argv`` list.
        passthrough: hand the raw arguments after the name to ``run``.
    """

    name: str
    help: str
    description: str
    configure: Callable[[argparse.ArgumentParser], None] | None
    run: Callable
    passthrough: bool = False


# -- small shared pieces -------------------------------------------------------------------

def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not value > 0.0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}")
    return value


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback of an error")


def _add_formats(parser: argparse.ArgumentParser) -> None:
    from .plotting import FORMATS

    parser.add_argument("--format", nargs="+", choices=FORMATS, default=["png"],
                        metavar="FMT", dest="formats",
                        help=f"figure formats, any of {', '.join(FORMATS)} (default: png)")


class _ProgressBar:
    """A one-line progress bar on a terminal's stderr (silent when stderr is not a tty)."""

    _PHASES = {"simulate": "simulating", "write": "writing"}

    def __init__(self, stream, enabled: bool):
        self.stream = stream
        self.enabled = enabled
        self.width = 30

    def __call__(self, phase: str, done: int, total: int, label: str) -> None:
        if not self.enabled or total <= 0:
            return
        filled = round(self.width * done / total)
        bar = "#" * filled + "." * (self.width - filled)
        text = f"\r{self._PHASES.get(phase, phase):<11}[{bar}] {done:>3}/{total:<3} {label}"
        self.stream.write(text.ljust(80)[:100])
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def _progress(args) -> _ProgressBar:
    enabled = not args.no_progress and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    return _ProgressBar(sys.stderr, enabled)


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(f"{h:<{w}}" for h, w in zip(header, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(f"{str(c):<{w}}" for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(out)


def _deg_pair(values) -> str:
    import math

    return " / ".join("n/a" if x is None else f"{math.degrees(x):.4f}" for x in values)


# -- reproduce -----------------------------------------------------------------------------

def _configure_reproduce(p: argparse.ArgumentParser) -> None:
    from .study import STUDY_CONTROLLERS

    p.add_argument("--out", default="tdcontrol-results", metavar="DIR", type=Path,
                   help="output directory (default: tdcontrol-results)")
    p.add_argument("--case", nargs="+", type=int, choices=(1, 2, 3), default=[1, 2, 3],
                   metavar="N", dest="cases", help="cases to run, any of 1 2 3 (default: all)")
    p.add_argument("--noise-variant", choices=("A", "B", "both"), default="both",
                   help="case 2's noise placement: A (noise in the error only, the headline), "
                        "B (noise through the finite differences, the sensitivity run) or "
                        "both (default: both)")
    _add_formats(p)
    p.add_argument("--duration", type=_positive_float, metavar="SECONDS",
                   help="shorten every run to at most SECONDS (for quick looks; default: the "
                        "paper's 15 s, 16 s for case 3)")
    p.add_argument("--controllers", nargs="+", default=list(STUDY_CONTROLLERS), metavar="NAME",
                   help="controllers to run (default: " + " ".join(STUDY_CONTROLLERS) + "; "
                        "the figures show the TDC family only)")
    p.add_argument("--seed", type=_nonnegative_int, default=0,
                   help="seed of case 2's measurement noise (default: 0)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (it is shown only on a terminal anyway)")


def _run_reproduce(args) -> int:
    from .study import reproduce

    variants = ("A", "B") if args.noise_variant == "both" else (args.noise_variant,)
    start = time.perf_counter()
    st = reproduce(args.out, cases=args.cases, noise_variants=variants, formats=args.formats,
                   controllers=args.controllers, duration=args.duration, seed=args.seed,
                   progress=_progress(args))
    elapsed = time.perf_counter() - start
    rows = []
    diverged = []
    for rs in st.sets:
        for name, res in rs.results.items():
            rec = res.metrics(windows=None) if res.ok else None
            peak = " / ".join(f"{abs(res.tau[:, j]).max():.1f}" for j in range(res.n))
            rows.append([rs.key, name, _deg_pair(rec["rmse"]) if rec else "n/a",
                         _deg_pair(rec["rmse_after_1s"]) if rec else "n/a", peak, res.status])
            if not res.ok:
                diverged.append(f"{rs.key} {name}: {res.message}")
    print(_table(rows, ["set", "controller", "RMSE j1/j2 [deg]", "RMSE t>=1s [deg]",
                        "max|tau| j1/j2 [N m]", "status"]))
    print()
    claim_rows = []
    for claim in st.claims["claims"]:
        verdicts = ", ".join(f"{k}: {vd['verdict']}" for k, vd in claim["verdicts"].items())
        claim_rows.append([f"claim {claim['id']}", verdicts or "not concerned"])
    print(_table(claim_rows, ["paper claim", "verdict per set (see report.md)"]))
    print()
    print(f"{sum(len(s.results) for s in st.sets)} runs simulated in {st.wall_time:.1f} s, "
          f"{elapsed:.1f} s in all; report: {args.out / 'report.html'}")
    for line in diverged:
        print(f"{PROG}: warning: diverged: {line}", file=sys.stderr)
    return EXIT_DIVERGED if diverged else EXIT_OK


# -- run -----------------------------------------------------------------------------------

def _configure_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("--case", type=int, choices=(1, 2, 3), metavar="N",
                   help="start from the paper's case N (1, 2 or 3); overrides the file's "
                        "'case'")
    p.add_argument("--config", type=Path, metavar="FILE.toml",
                   help="run file (TOML) naming the trajectory, controller, plant, disturbance "
                        "and noise; see the examples/ folder")
    p.add_argument("--controller", metavar="NAME",
                   help="tdc, ntsm, cntsm, antsm or computed-torque (default: the file's, or "
                        "antsm for a paper case)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                   help="override one setting, VALUE read as TOML (eta=30, "
                        "M_bar=[0.05,0.06], noise.variant=B, trajectory.points_deg=[...]); "
                        "repeatable, applied after the file and the other flags")
    p.add_argument("--out", default="tdcontrol-run", metavar="DIR", type=Path,
                   help="output directory (default: tdcontrol-run)")
    p.add_argument("--duration", type=_positive_float, metavar="SECONDS",
                   help="simulated time [s] (default: the case's or the file's)")
    _add_formats(p)


def _run_run(args) -> int:
    from . import config
    from .study import RunSet, metrics_document, write_run_set

    if args.case is None and args.config is None:
        raise _UsageError("run: give --case N or --config FILE.toml (see 'tdcontrol run "
                          "--help')")
    doc = config.load_document(args.config) if args.config is not None else {}
    if args.case is not None:
        doc["case"] = args.case
    for key, value in (("controller", ("name", args.controller)),
                       ("run", ("duration", args.duration))):
        if value[1] is not None:
            table = doc.setdefault(key, {})
            if isinstance(table, dict):
                table[value[0]] = value[1]
    prefix = f"{args.config}: " if args.config is not None else ""
    try:
        config.from_document(doc)
    except TdcontrolError as exc:
        raise TdcontrolError(f"{prefix}{exc}") from exc
    for item in args.sets:
        doc = config.set_value(doc, item)
    try:
        cfg = config.from_document(doc)
    except TdcontrolError as exc:
        raise TdcontrolError(f"after --set: {exc}") from exc
    result = cfg.run()
    name = cfg.controller.name
    windows = tuple((a, min(b, cfg.duration)) for a, b in cfg.windows if a < cfg.duration)
    rs = RunSet(key=cfg.label, case=cfg.case, noise_variant=None if cfg.noise is None else
                cfg.noise.variant, duration=cfg.duration, windows=windows,
                results={name: result})
    out = Path(args.out)
    paths = write_run_set(rs, out, formats=args.formats, figure_controllers=None,
                          settings={"config": doc, "label": cfg.label},
                          window_names=None, title=f"{cfg.label} ({name})")
    text = config.dumps(doc)
    (out / "run.toml").write_text(text, encoding="utf-8")
    rec = metrics_document(rs)["controllers"][name]
    print(_table([[cfg.label, name, _deg_pair(rec["rmse"]), _deg_pair(rec["rmse_after_1s"]),
                   " / ".join(f"{abs(result.tau[:, j]).max():.1f}" for j in range(result.n)),
                   result.status]],
                 ["run", "controller", "RMSE j1/j2 [deg]", "RMSE t>=1s [deg]",
                  "max|tau| j1/j2 [N m]", "status"]))
    print(f"wrote {paths['metrics']}, figures and results/{name}.npz in {out}")
    if not result.ok:
        print(f"{PROG}: warning: diverged: {result.message}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


# -- pass-through commands: bench, tune, sweep -------------------------------------------

def _passthrough(name: str, module_name: str):
    """The command ``name``, which hands its raw arguments to ``module_name.main(argv)``."""

    def run(argv: list[str]) -> int:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            raise MissingDependency(f"{name}: this installation of tdcontrol has no {name} "
                                    f"module ({module_name})") from None
        status = module.main(argv)
        return EXIT_OK if status is None else int(status)

    return run


COMMANDS = (
    Command("reproduce", "run the paper's three cases and write figures, metrics and a report",
            "Run the paper's comparative study: cases 1-3 with the controllers antsm, cntsm, "
            "ntsm (the paper's three), tdc and computed-torque (extras), case 2 with both noise "
            "placements. Writes DIR/report.md and DIR/report.html (verdicts on the paper's "
            "claims), DIR/claims.json, DIR/metrics.csv and, per set (case1, case2, "
            "case2-noiseB, case3), DIR/<set>/ with the nine-panel and zoom figures, "
            "metrics.json, metrics.csv and results/<controller>.npz.",
            _configure_reproduce, _run_reproduce),
    Command("run", "simulate one custom run (a paper case with overrides, or a TOML run file)",
            "Simulate one controller on a paper case (--case, with --set overrides) or on the "
            "set-up of a TOML run file (--config); flags override the file. Writes, in DIR: "
            "metrics.json and metrics.csv (the schema of reproduce, one controller), "
            "<label>-overview.png, <label>-zoom.png (when the run has zoom windows), "
            "results/<controller>.npz and run.toml (the run file that repeats the run).",
            _configure_run, _run_run),
    Command("bench", "benchmark the simulator (arguments go to tdcontrol.bench)",
            "Run the benchmarks of tdcontrol.bench; every argument after 'bench' is handed to "
            "it ('tdcontrol bench --help' shows its options).", None,
            _passthrough("bench", "tdcontrol.bench"), passthrough=True),
    Command("tune", "tune a controller: the paper's Remark 1 procedure or Optuna",
            "Tune the controller's gains on a paper case, by the six steps of the paper's "
            "Remark 1 (--procedure remark1) or with Optuna on a robust Monte Carlo objective "
            "(--procedure optuna); 'tdcontrol tune --help' shows the options.", None,
            _passthrough("tune", "tdcontrol.tuning"), passthrough=True),
    Command("sweep", "run a resumable parameter sweep from a TOML spec",
            "Run a grid or random sweep over parameters and Monte Carlo seeds, appended chunk by "
            "chunk to a Parquet table so that a rerun resumes; in-process, or on Dask with "
            "--scheduler / --dask-local ('tdcontrol sweep --help' shows the options).", None,
            _passthrough("sweep", "tdcontrol.sweep"), passthrough=True),
)


# -- entry point ---------------------------------------------------------------------------

def _build_parser() -> _Parser:
    from . import __version__

    parser = _Parser(prog=PROG, description="Model-free trajectory tracking control of robot "
                     "manipulators: the paper's study, custom runs and benchmarks.",
                     epilog="Exit status: 0 success, 1 a simulation diverged (its artefacts "
                            "are still written), 2 bad arguments or input files.",
                     allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for cmd in COMMANDS:
        if cmd.passthrough:
            sub.add_parser(cmd.name, help=cmd.help, description=cmd.description,
                           add_help=False)
            continue
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description,
                           allow_abbrev=False)
        cmd.configure(p)
        _add_common(p)
    return parser


def _split_passthrough(argv: list[str]):
    """``(global options, command, its raw arguments)`` when ``argv`` names a pass-through
    command, else None."""
    for i, token in enumerate(argv):
        if not token.startswith("-"):
            cmd = next((c for c in COMMANDS if c.name == token), None)
            if cmd is not None and cmd.passthrough:
                return argv[:i], cmd, argv[i + 1:]
            return None
    return None


def _one_line(message: str) -> str:
    return " ".join(str(message).split())


def main(argv: list[str] | None = None) -> int:
    """Run the ``tdcontrol`` command line with ``argv`` (default ``sys.argv[1:]``).

    Returns:
        The exit status (see the module docstring).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = False
    try:
        parser = _build_parser()
        split = _split_passthrough(argv)
        if split is not None:
            head, cmd, rest = split
            debug = parser.parse_args(head).debug
            return cmd.run(rest)
        args = parser.parse_args(argv)
        debug = getattr(args, "debug", False)
        if args.command is None:
            raise _UsageError("a command is required: "
                              + ", ".join(c.name for c in COMMANDS) + f" (see '{PROG} --help')")
        cmd = next(c for c in COMMANDS if c.name == args.command)
        return cmd.run(args)
    except SystemExit as exc:  # --help, --version
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (_UsageError, TdcontrolError, OSError) as exc:
        if debug:
            raise
        print(f"{PROG}: error: {_one_line(_describe(exc))}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # a bug: say so on one line, the traceback with --debug
        if debug:
            raise
        print(f"{PROG}: error: internal error: {type(exc).__name__}: {_one_line(exc)} "
              f"(run with --debug for the traceback)", file=sys.stderr)
        return EXIT_DIVERGED


def _describe(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"cannot access {exc.filename}: {exc.strerror or exc}"
    return str(exc)
