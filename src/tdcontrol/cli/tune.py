"""``tdcontrol tune``: the paper's Remark 1 procedure, or Optuna on a robust Monte Carlo
objective (:mod:`tdcontrol.studies.tuning`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..cases import catalogue, paper
from ..errors import ParameterError
from ..studies import tuning
from ..studies.optuna_storage import in_memory, redact
from ._common import (
    EXIT_OK,
    Command,
    UsageError,
    add_robot,
    default_out,
    emit,
    nonnegative_int,
    positive_float,
    positive_int,
    progress,
    say,
)
from ._options import add_controller_option, add_out_option


def _configure(p: argparse.ArgumentParser) -> None:
    p.description = ("Tune a controller of the paper. --procedure remark1 runs the six steps "
                    "of the paper's Remark 1 (one sweep per step, tables as CSV, plots as PNG, "
                    "the tuned ANTSM parameters as a run file remark1.toml). --procedure "
                    "optuna searches the parameters with Optuna for the lowest robust "
                    "objective mean + kappa std of the RMSE over Monte Carlo draws; the study "
                    "is stored (SQLite in the output directory by default), so a rerun "
                    "continues it.")
    p.add_argument("--procedure", choices=("remark1", "optuna"), required=True,
                   help="remark1: the paper's procedure; optuna: optimizer tuning")
    p.add_argument("--case", type=_case, default=None, metavar="CASE",
                   help="the paper's case (1, 2, 3), or for --procedure optuna any case of the "
                        f"catalogue by name ({', '.join(catalogue.available())}) (default: 1)")
    add_robot(p, "for --procedure optuna, a robot scenario by its arm instead of --case: "
                 "panda, ur5 or iiwa (MuJoCo, needs pip install 'tdcontrol[robots]'), its first "
                 "joint-space scenario or the one of --scenario; two-link: the paper's arm, "
                 "the case of --case")
    p.add_argument("--scenario", metavar="KIND",
                   help="with --robot, the scenario's kind (payload, tracking, circle; "
                        "default: the robot's first joint-space scenario)")
    add_out_option(p, "output directory (default: tdcontrol-tune-<procedure>-case<case>, "
                      "-<name> for a case name)",
                   default=None)
    p.add_argument("--objective", default="rmse", choices=tuning.OBJECTIVES,
                   help="per-run performance, merged over the joints")
    p.add_argument("--duration", type=positive_float, default=None, metavar="SECONDS",
                   help="shorten every run to SECONDS (default: the case's duration)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                       help="run on this Dask scheduler's workers (default: in this process)")
    where.add_argument("--dask-local", type=positive_int, metavar="N", default=None,
                       help="run on a local Dask cluster of N worker processes")
    r = p.add_argument_group("remark1")
    r.add_argument("--degrade", type=float, default=tuning.DEGRADE,
                   help="relative rise of the objective over the best so far that counts as "
                        "degraded")
    r.add_argument("--chatter", type=float, default=tuning.CHATTER,
                   help="the torque chatters when its total variation exceeds this factor "
                        "times that of the first run of step 1 (smallest M_bar)")
    o = p.add_argument_group("optuna")
    add_controller_option(o, "controller to tune: the paper's laws, tdc, or the model-free "
                             "baselines pid and tde-sta (on the paper's cases and the "
                             "joint-space robot scenarios, from the scenario's gains)",
                          choices=tuple(tuning.TUNABLE), metavar=None, default="antsm")
    o.add_argument("--trials", type=nonnegative_int, default=50, metavar="N",
                   help="trials to run now (added to the stored study)")
    o.add_argument("--storage", default=None, metavar="URL",
                   help="Optuna storage URL, where the study is kept between runs (default: "
                        "sqlite:///DIR/optuna.db); an in-memory database (sqlite:///, "
                        "sqlite:///:memory:) is refused: it would vanish with the run")
    o.add_argument("--study-name", default=None, metavar="NAME",
                   help="study name (default: case<case>-<controller>, -mo when "
                        "multi-objective)")
    o.add_argument("--mc-runs", type=positive_int, default=8, metavar="M",
                   help="Monte Carlo draws (disturbance, payload, noise) per trial")
    o.add_argument("--mc-seed", type=nonnegative_int, default=0, help="base seed of the draws")
    o.add_argument("--kappa", type=float, default=1.0, metavar="K",
                   help="robust objective: mean + K x std of the objective over the draws")
    o.add_argument("--multi-objective", action="store_true",
                   help="second objective: mean torque total variation (Pareto front)")
    o.add_argument("--max-tv", type=float, default=None, metavar="NM",
                   help="constraint: mean torque total variation at most NM N m (trials "
                        "above are infeasible)")
    o.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the sampler (TPE)")




def _case(text: str) -> int | str:
    """``--case``: the paper's number or a catalogue name."""
    if text.isdigit():
        if int(text) not in paper.CASES:
            raise argparse.ArgumentTypeError(f"the paper's cases are 1, 2, 3, got {text}")
        return int(text)
    if text not in catalogue.available():
        raise argparse.ArgumentTypeError(
            f"unknown case {text!r}; cases: 1, 2, 3, {', '.join(catalogue.available())}")
    return text


def _label(case: int | str) -> str:
    return case if isinstance(case, str) else f"case{case}"


def _resolve_case(args) -> int | str:
    """The case of ``--case``, or of ``--robot NAME`` (``--scenario KIND``): a robot's
    scenario by :func:`tdcontrol.cases.scenarios.scenario_name`; ``two-link`` is the paper's
    arm, the case of ``--case`` (default 1)."""
    from ..cases import scenarios
    from ..plants.robots import ARMS, TWO_LINK

    if args.robot is None or args.robot == TWO_LINK:
        if args.scenario is not None:
            arms = [a for a in ARMS if a != TWO_LINK]
            raise UsageError("tune: --scenario names a robot scenario: give it with --robot "
                             f"{', '.join(arms[:-1])} or {arms[-1]} (or give --case NAME)")
        return 1 if args.case is None else args.case
    if args.case is not None:
        raise UsageError(f"tune: --case and --robot {args.robot} both choose the case: give one "
                         f"(--robot {args.robot} is the case {_robot_scenarios(args.robot)[0]})")
    if args.scenario is None:
        return _robot_scenarios(args.robot)[0]
    return scenarios.scenario_name(args.robot, args.scenario)


def _robot_scenarios(robot: str) -> list[str]:
    """The scenarios of ``robot``, the joint-space ones first (what ``run --robot`` runs)."""
    from ..cases import scenarios

    names = [n for n in scenarios.available() if scenarios.info(n).robot == robot]
    return sorted(names, key=lambda n: isinstance(scenarios.info(n), scenarios.TaskScenarioSpec))


def _run(args) -> int:
    bar = progress(args, unit="runs" if args.procedure == "remark1" else "trials")
    # With --json the lines per step go to standard error: standard output holds the document.
    stream = sys.stderr if args.json else sys.stdout
    log = None if args.quiet else (lambda line: bar.note(line, stream))
    try:
        return _tune(args, log, bar)
    finally:
        bar.close()


def _tune(args, log, bar) -> int:
    args.case = _resolve_case(args)
    if args.procedure != "remark1" and args.storage is not None and in_memory(args.storage):
        # The study would vanish with this process: the next run would silently start over.
        raise UsageError(f"tune: --storage {redact(args.storage)!r} is an in-memory database, "
                         "which vanishes when the run ends, so the study could never be "
                         "resumed; give a file (sqlite:///optuna.db) or a database server, or "
                         "leave --storage out for DIR/optuna.db")
    out = Path(args.out) if args.out else default_out("tune",
                                                      f"{args.procedure}-{_label(args.case)}")
    with tuning.quiet_optuna():
        if args.procedure == "remark1":
            if isinstance(args.case, str):
                given = (f"--robot {args.robot}" if args.robot is not None
                         else f"--case {args.case}")
                raise ParameterError(f"--procedure remark1 runs on the paper's cases 1, 2, 3 "
                                     f"(its grids are the paper arm's), got {given}; "
                                     "--procedure optuna takes any case",
                                     owner="tune", name="case", value=args.case)
            res = tuning.remark1(args.case, objective=args.objective, degrade=args.degrade,
                                 chatter=args.chatter, duration=args.duration, out=out,
                                 scheduler=args.scheduler, n_workers=args.dask_local, log=log,
                                 progress=bar)
            say(args, f"remark1 on case {res.case}: {res.n_runs} runs in {res.wall_time:.1f} s; "
                  f"{res.objective} tuned {res.final_value:.5g}, paper's parameters "
                  f"{res.paper_value:.5g}")
            say(args, f"tuned parameters: {res.files['remark1.toml']}")
            emit(args, {"command": "tune", "procedure": "remark1", "out": out,
                        "case": res.case, "n_runs": res.n_runs, "wall_time_s": res.wall_time,
                        "objective": res.objective, "tuned_value": res.final_value,
                        "paper_value": res.paper_value, "files": res.files})
            return EXIT_OK
        res = tuning.optimize(args.case, controller=args.controller, trials=args.trials,
                              mc_runs=args.mc_runs, kappa=args.kappa, mc_seed=args.mc_seed,
                              objective=args.objective, multi_objective=args.multi_objective,
                              storage=args.storage, study_name=args.study_name, out=out,
                              duration=args.duration, seed=args.seed, max_tv=args.max_tv,
                              scheduler=args.scheduler, n_workers=args.dask_local, log=log,
                              progress=bar)
    if res.n_trials:
        start = tuning.start_label(args.case, args.controller)
        say(args, f"optuna study {res.study_name!r}: {res.n_trials} completed trials in "
              f"{redact(res.storage)}; robust objective: {start} "
              f"{res.start[0]:.5g} (torque TV {res.start_tv:.4g} N m), best "
              f"{res.best[0]:.5g} (trial {res.best_number}, torque TV "
              f"{res.best_tv:.4g} N m)"
              + ("" if res.best_feasible else "; no trial met --max-tv yet"))
        say(args, f"best parameters: {res.files.get('optuna.toml') or res.files['best.json']}")
    else:
        say(args, f"optuna study {res.study_name!r}: no completed trial yet")
    emit(args, {"command": "tune", "procedure": "optuna", "out": out,
                "study_name": res.study_name, "storage": redact(str(res.storage)),
                "n_trials": res.n_trials,
                "start": list(res.start) if res.n_trials else None,
                "best": list(res.best) if res.n_trials else None,
                "best_trial": res.best_number if res.n_trials else None,
                "files": res.files})
    return EXIT_OK


COMMAND = Command(
    "tune", "tune a controller: the paper's Remark 1 procedure or Optuna",
    "Tune the controller's gains on a paper case, by the six steps of the paper's Remark 1 "
    "(--procedure remark1) or with Optuna on a robust Monte Carlo objective "
    "(--procedure optuna, on any case of the catalogue: --case NAME, or a robot's scenario "
    "with --robot NAME).", _configure, _run)
