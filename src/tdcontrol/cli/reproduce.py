"""``tdcontrol reproduce``: the paper's whole study, and the robot scenarios with ``--robots``."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import MissingDependency
from ._common import (
    EXIT_DIVERGED,
    EXIT_OK,
    PROG,
    Command,
    add_formats,
    deg_pair,
    emit,
    nonnegative_int,
    per_joint_header,
    positive_float,
    progress,
    say,
    text_table,
)
from ._options import add_out_option


def _configure_reproduce(p: argparse.ArgumentParser) -> None:
    from ..studies.reproduce import STUDY_CONTROLLERS

    add_out_option(p, "output directory (default: tdcontrol-reproduce)",
                   default="tdcontrol-reproduce", type=Path)
    p.add_argument("--case", nargs="+", type=int, choices=(1, 2, 3), default=[1, 2, 3],
                   metavar="N", dest="cases", help="cases to run, any of 1 2 3 (default: all)")
    p.add_argument("--noise-variant", choices=("A", "B", "both"), default="both",
                   help="case 2's noise placement: A (noise in the error only, the headline), "
                        "B (noise through the finite differences, the sensitivity run) or "
                        "both (default: both)")
    add_formats(p)
    p.add_argument("--duration", type=positive_float, metavar="SECONDS",
                   help="shorten every run to at most SECONDS (for quick looks; default: the "
                        "paper's 15 s, 16 s for case 3)")
    p.add_argument("--controllers", nargs="+", default=list(STUDY_CONTROLLERS), metavar="NAME",
                   choices=STUDY_CONTROLLERS,
                   help="controllers to run (default: " + " ".join(STUDY_CONTROLLERS) + "; "
                        "the figures show the TDC family only)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the measurement noise, case 2's and the robots' (default: 0)")
    p.add_argument("--robots", action="store_true",
                   help="also run the robot scenarios (panda-payload, ur5-tracking, and "
                        "panda-circle in task space) with the same controllers and write "
                        "DIR/<scenario>/ and a Robots section of the report; needs pip "
                        "install 'tdcontrol[robots]'; --duration applies to them too (each "
                        "lasts 10 s)")
    p.add_argument("--robustness", action="store_true",
                   help="also run the robustness study on the two-link arm (tdcontrol "
                        "robustness: every law against ladders of friction, quantisation, "
                        "actuator lag, latency, noise and payload, about 30 s) and write "
                        "DIR/robustness/ and a Robustness section of the report; --duration "
                        "shortens its runs too (5 s each by default)")


def _run_reproduce(args) -> int:
    from ..studies import reproduce as study
    from ..studies.reproduce import reproduce

    if args.robots:
        try:
            study.require_robots()
        except MissingDependency as exc:
            raise MissingDependency(f"reproduce --robots: {exc}") from exc
    variants = ("A", "B") if args.noise_variant == "both" else (args.noise_variant,)
    start = time.perf_counter()
    st = reproduce(args.out, cases=args.cases, noise_variants=variants, formats=args.formats,
                   controllers=args.controllers, duration=args.duration, seed=args.seed,
                   robots=args.robots, robustness=args.robustness, progress=progress(args))
    elapsed = time.perf_counter() - start
    rows, runs_doc, diverged = [], [], []
    for rs in st.sets:
        for name, res in rs.results.items():
            rec = res.metrics(windows=None) if res.ok else None
            peak = " / ".join(f"{abs(res.tau[:, j]).max():.1f}" for j in range(res.n))
            rows.append([rs.key, name, deg_pair(rec["rmse"]) if rec else "n/a",
                         deg_pair(rec["rmse_after_1s"]) if rec else "n/a", peak, res.status])
            runs_doc.append({"set": rs.key, "controller": name, "status": res.status,
                             "message": res.message,
                             "rmse_rad": rec["rmse"] if rec else None,
                             "rmse_after_1s_rad": rec["rmse_after_1s"] if rec else None,
                             "max_abs_tau_Nm": np.abs(res.tau).max(axis=0)})
            if not res.ok:
                diverged.append(f"{rs.key} {name}: {res.message}")
    # The paper's sets are all the two-link arm; a mix of joint counts says "per joint".
    counts = {res.n for rs in st.sets for res in rs.results.values()}
    n = counts.pop() if len(counts) == 1 else None
    say(args, text_table(rows, [
        "set", "controller",
        "RMSE per joint [deg]" if n is None else per_joint_header("RMSE", "deg", n),
        "RMSE t>=1s [deg]",
        "max|tau| per joint [N m]" if n is None else per_joint_header("max|tau|", "N m", n),
        "status"]))
    say(args)
    claim_rows = []
    for claim in st.claims["claims"]:
        verdicts = ", ".join(f"{k}: {vd['verdict']}" for k, vd in claim["verdicts"].items())
        claim_rows.append([f"claim {claim['id']}", verdicts or "not concerned"])
    say(args, text_table(claim_rows, ["paper claim", "verdict per set (see report.md)"]))
    say(args)
    if st.robots:
        diverged += _print_robots(args, st.robots)
        say(args)
    if st.task_robots:
        diverged += _print_task_robots(args, st.task_robots)
        say(args)
    if st.robustness is not None:
        _print_robustness(args, st.robustness)
        say(args)
    robot_sets = (*st.robots, *st.task_robots)
    runs = sum(len(s.results) for s in st.sets) + sum(len(s.results) for s in robot_sets)
    wall = st.wall_time + sum(s.wall_time for s in robot_sets)
    say(args, f"{runs} runs simulated in {wall:.1f} s, {elapsed:.1f} s in all; report: "
          f"{args.out / 'report.html'}")
    say(args, _timing_line(st.timings))
    document = {"command": "reproduce", "out": args.out, "runs": runs_doc,
                "verdicts": {str(c["id"]): {k: vd["verdict"] for k, vd in c["verdicts"].items()}
                             for c in st.claims["claims"]},
                "claims": args.out / "claims.json",
                "robots": [_robot_doc(ss) for ss in robot_sets],
                "report": args.out / "report.html", "wall_time_s": elapsed,
                "timings_s": st.timings}
    if st.robustness is not None:
        document["robustness"] = {"json": args.out / "robustness" / "robustness.json",
                                  "breaking_levels": _breaking_levels(st.robustness)}
    emit(args, document)
    for line in diverged:
        say(args, f"{PROG}: warning: diverged: {line}", file=sys.stderr)
    return EXIT_DIVERGED if diverged else EXIT_OK


def _print_robustness(args, study) -> None:
    """Where each law breaks in the robustness study (``--robustness``), one row per law."""
    from ..studies.robustness import break_text

    doc = study.to_dict()
    effects = list(study.ladders)
    rows = [[law, *[break_text(doc, law, e) for e in effects]] for law in study.controllers]
    say(args, f"robustness ({study.duration:g} s runs): where each law breaks (RMSE > "
              f"{study.threshold:g} x its ideal RMSE, or diverged); see report.md")
    say(args, text_table(rows, ["controller", *effects]))


def _breaking_levels(study) -> dict:
    """``{law: {effect: breaking level or None}}`` of the robustness study."""
    return {law: {e: study.breaking_level(law, e) for e in study.ladders}
            for law in study.controllers}


def _timing_line(timings) -> str:
    """Where the time went: simulation, the sets' figures and files, the report [s]."""
    processes = timings.get("processes", 1)
    where = "serially" if processes == 1 else f"by {processes} processes side by side"
    parts = [f"simulation {timings['simulate']:.1f} s"]
    if "robots" in timings:
        parts.append(f"robots {timings['robots']:.1f} s")
    if "robustness" in timings:
        parts.append(f"robustness {timings['robustness']:.1f} s (its files "
                     f"{timings.get('robustness_files', 0.0):.1f} s)")
    inner = f"figures {timings['figures']:.1f} s, files {timings['files']:.1f} s"
    if "task_space" in timings:
        inner += f", task space {timings['task_space']:.1f} s"
    parts.append(f"sets written {where} in {timings['sets']:.1f} s ({inner}"
                 + (", summed over the processes)" if processes > 1 else ")"))
    parts.append(f"claims and metrics.csv {timings['claims']:.2f} s")
    parts.append(f"report {timings['report']:.2f} s")
    return "time: " + "; ".join(parts)


def _robot_rows(scenario_sets) -> tuple[list, list, list]:
    """Summary rows of robot runs (RMSE over all joints per window [deg]) and divergences."""
    from ..studies.report import scenario_winners
    from ..studies.reproduce import scenario_document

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


def _print_robots(args, scenario_sets) -> list[str]:
    rows, diverged, best = _robot_rows(scenario_sets)
    say(args, text_table(rows, ["scenario", "controller",
                                "RMSE over all joints [deg] per window", "saturated",
                                "status"]))
    for line in best:
        say(args, line)
    return diverged


def _print_task_robots(args, task_sets) -> list[str]:
    """The table of the task-space scenarios (Cartesian position RMSE per window [mm])."""
    from ..studies.task_space import task_scenario_document

    rows, diverged = [], []
    for ts in task_sets:
        doc = task_scenario_document(ts)
        for name, rec in doc["controllers"].items():
            cells = "; ".join(f"{w} {val:.4f}" for w, val in rec["position_rmse_mm"].items())
            rows.append([ts.name, name, cells, rec["status"]])
            if rec["status"] != "ok":
                diverged.append(f"{ts.name} {name}: {rec['message']}")
    say(args, text_table(rows, ["scenario", "controller", "position RMSE [mm] per window",
                                "status"]))
    return diverged


def _robot_doc(ss) -> dict:
    """A robot scenario's runs for the JSON document."""
    return {"scenario": ss.name,
            "runs": [{"controller": name, "status": res.status, "message": res.message}
                     for name, res in ss.results.items()]}


COMMAND = Command(
    "reproduce", "run the paper's three cases and write figures, metrics and a report",
    "Run the paper's comparative study: cases 1-3 with the controllers antsm, cntsm, "
    "ntsm (the paper's three), tdc and computed-torque (extras), case 2 with both noise "
    "placements. Writes DIR/report.md and DIR/report.html (verdicts on the paper's "
    "claims), DIR/claims.json, DIR/metrics.csv and, per set (case1, case2, "
    "case2-noiseB, case3), DIR/<set>/ with the nine-panel and zoom figures, "
    "metrics.json, metrics.csv and results/<controller>.npz. With --robots, also "
    "the robot scenarios panda-payload and ur5-tracking (MuJoCo, about 2 x 5 x 10 s "
    "of simulated time) in DIR/<scenario>/ and a Robots section of the report, and the "
    "task-space scenario panda-circle (6 x 10 s) in DIR/panda-circle/: its end-effector "
    "figure, metrics.json / metrics.csv (position RMSE [mm]) and results. With --robustness, "
    "also the two-link robustness study (tdcontrol robustness) in DIR/robustness/ and a "
    "section of the report.",
    _configure_reproduce, _run_reproduce)
