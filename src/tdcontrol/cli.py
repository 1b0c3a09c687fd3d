"""The ``tdcontrol`` command: a thin layer over :mod:`tdcontrol.study` and
:mod:`tdcontrol.config`.

Subcommands are listed in :data:`COMMANDS` (``reproduce``, ``run``, ``check-mbar``, and the
pass-through ``bench``, ``tune``, ``sweep``); each is one ``_configure_<name>(parser)`` that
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
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from . import _validate as v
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


def _int_at_least(low: int):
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


_nonnegative_int = _int_at_least(0)
_positive_int = _int_at_least(1)


def _real(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None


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

    _PHASES = {"simulate": "simulating", "robots": "robots", "write": "writing"}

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
                   help="seed of the measurement noise, case 2's and the robots' (default: 0)")
    p.add_argument("--robots", action="store_true",
                   help="also run the robot scenarios (panda-payload, ur5-tracking) with the "
                        "same controllers and write DIR/<scenario>/ and a Robots section of "
                        "the report; needs pip install 'tdcontrol[robots]'; --duration applies "
                        "to them too (each lasts 10 s)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (it is shown only on a terminal anyway)")


def _run_reproduce(args) -> int:
    from . import study
    from .study import reproduce

    if args.robots:
        try:
            study.require_robots()
        except MissingDependency as exc:
            raise MissingDependency(f"reproduce --robots: {exc}") from exc
    variants = ("A", "B") if args.noise_variant == "both" else (args.noise_variant,)
    start = time.perf_counter()
    st = reproduce(args.out, cases=args.cases, noise_variants=variants, formats=args.formats,
                   controllers=args.controllers, duration=args.duration, seed=args.seed,
                   robots=args.robots, progress=_progress(args))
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
    if st.robots:
        diverged += _print_robots(st.robots)
        print()
    runs = sum(len(s.results) for s in st.sets) + sum(len(s.results) for s in st.robots)
    wall = st.wall_time + sum(s.wall_time for s in st.robots)
    print(f"{runs} runs simulated in {wall:.1f} s, {elapsed:.1f} s in all; report: "
          f"{args.out / 'report.html'}")
    for line in diverged:
        print(f"{PROG}: warning: diverged: {line}", file=sys.stderr)
    return EXIT_DIVERGED if diverged else EXIT_OK


def _robot_rows(scenario_sets) -> tuple[list, list, list]:
    """Summary rows of robot runs (RMSE over all joints per window [deg]) and divergences."""
    from .study import scenario_document, scenario_winners

    rows, diverged, best = [], [], []
    for ss in scenario_sets:
        doc = scenario_document(ss)
        winners = scenario_winners(doc)
        for name, res in ss.results.items():
            cells = []
            for w in winners:
                value = dict(w["ranking"]).get(name)
                shown = "n/a" if value is None else f"{math.degrees(value):.4f}"
                cells.append(f"{w['window']} {shown}")
            sat = max(doc["controllers"][name]["saturation_fraction"] or [0.0])
            rows.append([ss.name, name, "; ".join(cells), f"{sat:.1%}", res.status])
            if not res.ok:
                diverged.append(f"{ss.name} {name}: {res.message}")
        if len(ss.results) > 1:
            best.append(f"{ss.name}: smallest RMSE " + ", ".join(
                f"{w['window']}: {w['winner']}" for w in winners))
    return rows, diverged, best


def _print_robots(scenario_sets) -> list[str]:
    rows, diverged, best = _robot_rows(scenario_sets)
    print(_table(rows, ["scenario", "controller", "RMSE over all joints [deg] per window",
                        "saturated", "status"]))
    for line in best:
        print(line)
    return diverged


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
    p.add_argument("--robot", metavar="NAME",
                   help="run a robot scenario instead (panda or ur5; needs pip install "
                        "'tdcontrol[robots]'); with --scenario, --controller, --set (the "
                        "overrides of tdcontrol.scenarios.run_scenario: eta=300, "
                        "payload_mass=3, payload_time=2.5, noise_sigma=0...) and --duration")
    p.add_argument("--scenario", metavar="NAME",
                   help="the robot scenario: payload or tracking with --robot, or the full "
                        "name (panda-payload, ur5-tracking); default with --robot: its only "
                        "scenario")
    p.add_argument("--out", default="tdcontrol-run", metavar="DIR", type=Path,
                   help="output directory (default: tdcontrol-run)")
    p.add_argument("--duration", type=_positive_float, metavar="SECONDS",
                   help="simulated time [s] (default: the case's, the file's or the "
                        "scenario's)")
    _add_formats(p)


def _run_run(args) -> int:
    from . import config
    from .study import RunSet, _write_text, metrics_document, write_run_set

    if args.robot is not None or args.scenario is not None:
        return _run_robot(args)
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
    _write_text(out / "run.toml", config.dumps(doc))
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


def _scenario_of(robot: str | None, scenario: str | None) -> str:
    """The full scenario name from ``--robot`` and ``--scenario`` (usage error otherwise)."""
    from . import robots, scenarios

    specs = scenarios.SCENARIO_SPECS
    arms = tuple(dict.fromkeys(spec.robot for spec in specs.values()))
    if robot is not None and robot not in arms:
        if robot in robots.available() or robot == "two-link":
            raise _UsageError(f"run: robot {robot!r} has no scenario; robots with a scenario: "
                              f"{', '.join(arms)} (scenarios: {', '.join(specs)})")
        hint = v.closest(robot, arms)
        raise _UsageError(f"run: unknown robot {robot!r}; robots with a scenario: "
                          f"{', '.join(arms)}" + (f" (did you mean {hint!r}?)" if hint else ""))
    if robot is None:
        if scenario in specs:
            return scenario
        kinds = {spec.kind for spec in specs.values()}
        hint = v.closest(scenario, specs)
        extra = (f"; the short name {scenario!r} needs --robot" if scenario in kinds else
                 (f" (did you mean {hint!r}?)" if hint else ""))
        raise _UsageError(f"run: unknown scenario {scenario!r}; valid: {', '.join(specs)}"
                          + extra)
    own = {spec.kind: name for name, spec in specs.items() if spec.robot == robot}
    if scenario is None:
        if len(own) == 1:
            return next(iter(own.values()))
        raise _UsageError(f"run: give --scenario for robot {robot!r}: "
                          f"{', '.join(own)}")
    if scenario in own:
        return own[scenario]
    if scenario in own.values():
        return scenario
    valid = ", ".join(f"{kind} ({name})" for kind, name in own.items())
    raise _UsageError(f"run: robot {robot!r} has no scenario {scenario!r}; valid: {valid}")


def _robot_overrides(args) -> dict:
    """``--duration`` and the ``--set KEY=VALUE`` overrides of a robot run, in that order."""
    from . import config, scenarios

    overrides = {}
    if args.duration is not None:
        overrides["duration"] = args.duration
    for item in args.sets:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise _UsageError(f"--set must be KEY=VALUE, got {item!r}")
        v.check_no_unknown("--set", [key], scenarios.OVERRIDES, what="key")
        try:
            overrides[key] = config.parse_value(text)
        except TdcontrolError as exc:
            raise TdcontrolError(f"--set {key}: {exc}") from exc
    return overrides


def _run_robot(args) -> int:
    import shlex

    from . import report, scenarios
    from .study import ScenarioSet, _write_text, scenario_winners, write_scenario_set

    if args.case is not None or args.config is not None:
        raise _UsageError("run: --robot/--scenario cannot be combined with --case or --config")
    name = _scenario_of(args.robot, args.scenario)
    controller = args.controller or "antsm"
    overrides = _robot_overrides(args)
    spec = scenarios.info(name)
    start = time.perf_counter()
    result = scenarios.run_scenario(name, controller, **overrides)
    wall = time.perf_counter() - start
    ss = ScenarioSet(name=name, results={controller: result}, duration=float(result.t[-1]),
                     full_duration=spec.duration, wall_time=wall)
    words = ["tdcontrol", "run", "--robot", spec.robot, "--scenario", spec.kind,
             "--controller", controller]
    for item in args.sets:
        words += ["--set", item]
    if args.duration is not None:
        words += ["--duration", f"{args.duration:g}"]
    command = " ".join(shlex.quote(w) for w in words)
    out = Path(args.out)
    key = f"{name}-{controller}"
    paths = write_scenario_set(ss, out, formats=args.formats, figure_controllers=None,
                               settings={"overrides": overrides, "command": command}, key=key)
    md, html = report.render_scenario_run(ss, paths, out, command=command, key=key)
    _write_text(out / "report.md", md)
    _write_text(out / "report.html", html)
    doc = paths["document"]
    rec = doc["controllers"][controller]
    rows = []
    for w in scenario_winners(doc):
        per_joint = rec["windows"].get(w["window"]) if w["span"] else rec[
            "rmse" if w["window"] == "whole run" else "rmse_after_1s"]
        rows.append([w["window"], _deg_pair(per_joint),
                     f"{math.degrees(w['ranking'][0][1]):.4f}"])
    print(f"{name} ({spec.title}), {controller}, {ss.duration:g} s, {result.status}; "
          f"saturated {max(rec['saturation_fraction'] or [0.0]):.1%} of the samples")
    print(_table(rows, ["window", "RMSE per joint [deg]", "all joints [deg]"]))
    print(f"wrote {paths['metrics']}, report.html, figures and results/{controller}.npz "
          f"in {out}")
    if not result.ok:
        print(f"{PROG}: warning: diverged: {result.message}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


# -- check-mbar ----------------------------------------------------------------------------

def _configure_check_mbar(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, metavar="NAME",
                   help="two-link (the paper's arm, tdcontrol.TwoLinkArm), or a MuJoCo arm: "
                        "panda, ur5, iiwa (needs pip install 'tdcontrol[robots]')")
    p.add_argument("--M-bar", nargs="+", metavar="VALUE", dest="M_bar",
                   help="the M_bar to check [kg m^2]: one value (times the identity) or one "
                        "per joint (default: the suggested diagonal)")
    p.add_argument("--samples", type=_positive_int, default=1000, metavar="N",
                   help="configurations sampled uniformly (default: 1000)")
    p.add_argument("--seed", type=_nonnegative_int, default=0,
                   help="seed of the sampling (default: 0)")
    p.add_argument("--margin", type=_real, default=0.02, metavar="M",
                   help="the suggestion aims at a condition of 1 - M (default: 0.02)")
    p.add_argument("--bounds", nargs="+", metavar="B",
                   help="where to sample: 'limits' (the joint limits, [-pi, pi] where there "
                        "are none; the default), 'scenario' (the box the via points of the "
                        "robot's scenario span plus 0.2 rad, where that scenario chooses its "
                        "M_bar), a scenario name, or two numbers per joint LO1 HI1 LO2 HI2 ... "
                        "[rad]")
    p.add_argument("--measure", choices=("norm", "spectral"), default="norm",
                   help="norm: ||I - M^-1 M_bar||_2, the paper's sufficient condition; "
                        "spectral: its spectral radius (default: norm)")
    p.add_argument("--json", action="store_true", help="print one JSON document instead")


def _numbers(tokens, what: str) -> list[float]:
    out = []
    for token in tokens:
        for part in token.replace(",", " ").split():
            try:
                out.append(float(part))
            except ValueError:
                raise _UsageError(f"check-mbar: {what} must be numbers, got {part!r}") from None
    if not out:
        raise _UsageError(f"check-mbar: {what} needs at least one number")
    return out


def _mbar_plant(robot: str):
    from . import robots
    from .plants.two_link import TwoLinkArm

    if robot == "two-link":
        return TwoLinkArm()
    valid = ("two-link", *robots.available())
    if robot not in valid:
        hint = v.closest(robot, valid)
        raise _UsageError(f"check-mbar: unknown robot {robot!r}; valid: {', '.join(valid)}"
                          + (f" (did you mean {hint!r}?)" if hint else ""))
    return robots.load(robot)


def _mbar_bounds(tokens, robot: str, plant):
    """``(bounds or None, description)`` from ``--bounds``."""
    import numpy as np

    from . import scenarios

    if not tokens or tokens == ["limits"]:
        has = getattr(plant, "joint_limits", None) is not None
        return None, "the joint limits" if has else "[-pi, pi] per joint"
    if len(tokens) == 1 and not tokens[0].lstrip("+-").replace(".", "").isdigit():
        word = tokens[0]
        own = [n for n, spec in scenarios.SCENARIO_SPECS.items() if spec.robot == robot]
        if word == "scenario":
            if not own:
                raise _UsageError(f"check-mbar: robot {robot!r} has no scenario; give "
                                  "--bounds limits or two numbers per joint")
            word = own[0]
        if word not in scenarios.SCENARIO_SPECS:
            raise _UsageError(f"check-mbar: --bounds must be 'limits', 'scenario', a scenario "
                              f"({', '.join(scenarios.SCENARIOS)}) or numbers, got {word!r}")
        if word not in own:
            raise _UsageError(f"check-mbar: scenario {word!r} is not on robot {robot!r}")
        return scenarios.scenario_bounds(word), f"the box of scenario {word}"
    values = _numbers(tokens, "--bounds")
    if len(values) != 2 * plant.n:
        raise _UsageError(f"check-mbar: --bounds takes two numbers per joint ({2 * plant.n} "
                          f"for {robot}), got {len(values)}")
    return np.array(values).reshape(plant.n, 2), "the given bounds"


def _run_check_mbar(args) -> int:
    import json

    import numpy as np

    from .analysis import suggest_M_bar, tde_condition

    plant = _mbar_plant(args.robot)
    bounds, where = _mbar_bounds(args.bounds, args.robot, plant)
    opts = {"n_samples": args.samples, "seed": args.seed, "bounds": bounds,
            "measure": args.measure}
    sug = suggest_M_bar(plant, margin=args.margin, **opts)
    if args.M_bar is None:
        cond, source = sug.condition, "suggestion"
    else:
        values = _numbers(args.M_bar, "--M-bar")
        cond = tde_condition(plant, values[0] if len(values) == 1 else values, **opts)
        source = "given"
    M = np.asarray(cond.M_bar)
    diagonal = bool(np.array_equal(M, np.diag(np.diag(M))))
    lo_hi = (np.asarray(bounds) if bounds is not None else
             np.stack([cond.samples.min(axis=0), cond.samples.max(axis=0)], axis=1))
    doc = {
        "robot": args.robot, "n": plant.n, "measure": args.measure, "samples": args.samples,
        "seed": args.seed, "region": where,
        "bounds": np.asarray(bounds).tolist() if bounds is not None else None,
        "M_bar": {"source": source, "matrix": M.tolist(),
                  "diagonal": np.diag(M).tolist() if diagonal else None},
        "condition": cond.value, "ok": cond.ok, "q_worst": cond.q_worst.tolist(),
        "suggestion": {"M_bar": np.asarray(sug.M_bar).tolist(), "value": sug.value,
                       "margin": args.margin, "target": sug.target, "ok": sug.ok,
                       "best": sug.best, "scale": sug.scale},
    }
    if args.json:
        print(json.dumps(doc, indent=2, allow_nan=False))
        return EXIT_OK
    symbol = "||I - M(q)^-1 M_bar||_2" if args.measure == "norm" else "rho(I - M(q)^-1 M_bar)"
    fmt = " ".join
    print(f"TDE condition on {args.robot} ({plant.n} joints): {args.samples} configurations "
          f"(seed {args.seed}) drawn in {where}")
    if bounds is None and where != "the given bounds":
        print("  sampled range [rad]: " + fmt(f"[{a:.3g}, {b:.3g}]" for a, b in lo_hi))
    label = "the suggestion" if source == "suggestion" else "given"
    values = np.diag(M) if diagonal else M.ravel()
    print(f"M_bar ({label}{'' if diagonal else ', full matrix, row by row'}) [kg m^2]: "
          + fmt(f"{x:.5g}" for x in values))
    verdict = ("below 1: the TDE condition holds on every sample" if cond.ok else
               "not below 1: the TDE condition fails")
    print(f"max_q {symbol} = {cond.value:.6f}, {verdict}")
    print("worst configuration q [rad]: " + fmt(f"{x:.4f}" for x in cond.q_worst))
    met = ("meets it" if sug.ok else
           f"does not meet it; no diagonal does better than {sug.best:.6f} here")
    print("suggested diagonal M_bar [kg m^2]: " + fmt(f"{x:.5g}" for x in sug.M_bar)
          + f" (measure {sug.value:.6f}; target 1 - {args.margin:g} = {sug.target:g}: {met})")
    print("a sampled maximum is a lower bound of the maximum over the whole region: use "
          "enough samples")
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
            "metrics.json, metrics.csv and results/<controller>.npz. With --robots, also "
            "the robot scenarios panda-payload and ur5-tracking (MuJoCo, about 2 x 5 x 10 s "
            "of simulated time) in DIR/<scenario>/ and a Robots section of the report.",
            _configure_reproduce, _run_reproduce),
    Command("run", "simulate one custom run (a paper case with overrides, a TOML run file, "
                   "or a robot scenario)",
            "Simulate one controller on a paper case (--case, with --set overrides) or on the "
            "set-up of a TOML run file (--config); flags override the file. Writes, in DIR: "
            "metrics.json and metrics.csv (the schema of reproduce, one controller), "
            "<label>-overview.png, <label>-zoom.png (when the run has zoom windows), "
            "results/<controller>.npz and run.toml (the run file that repeats the run). "
            "With --robot/--scenario, one controller on a robot scenario (MuJoCo): "
            "metrics.json (tdcontrol.scenarios.scenario_metrics, windows 'before payload' and "
            "'after payload'), metrics.csv, <scenario>-<controller>-overview.png (a row per "
            "joint), <scenario>-<controller>-zoom.png (with a payload in the run), "
            "results/<controller>.npz, and report.md / report.html with the RMSE tables and "
            "the settings (the overrides are in metrics.json).",
            _configure_run, _run_run),
    Command("check-mbar", "check the TDE stability condition of M_bar on an arm",
            "Evaluate max_q ||I - M(q)^-1 M_bar||_2 over sampled configurations for a given "
            "M_bar (default: the suggestion), print the diagonal M_bar suggested by "
            "tdcontrol.analysis.suggest_M_bar, whether the condition is below 1 and the worst "
            "configuration. Works on the paper's two-link arm without MuJoCo. Exit status 0 "
            "either way: read 'ok' in the --json output.",
            _configure_check_mbar, _run_check_mbar),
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
