"""``tdcontrol design``: M_bar, gains and a verification for a new robot, as a run file."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from ._common import (
    EXIT_DIVERGED,
    EXIT_FAILED,
    EXIT_OK,
    Command,
    UsageError,
    add_robot,
    default_out,
    emit,
    model_free_controllers,
    positive_float,
    say,
)
from ._options import add_controller_option, add_out_option

_CONTROLLERS = model_free_controllers()
MAX_SAMPLES = 100_000  # as tdcontrol.studies.design.MAX_SAMPLES (not imported: startup time)
# as tdcontrol.controllers.estimators.VELOCITY_ESTIMATORS (not imported: startup time)
VELOCITY_ESTIMATORS = ("difference", "levant", "kalman")
MAX_LATENCY = 50  # as tdcontrol.analysis.MAX_LATENCY_SAMPLES
DEFAULT_TOLERANCE = math.radians(1.0)  # as tdcontrol.studies.design.DEFAULT_TOLERANCE


def _samples(text: str) -> int:
    return _bounded_int(text, 1, MAX_SAMPLES)


def _latency(text: str) -> int:
    return _bounded_int(text, 0, MAX_LATENCY)


def _bounded_int(text: str, lo: int, hi: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"must be from {lo} to {hi}, got {value}")
    return value


def _velocity_option(text: str) -> tuple:
    """``KEY=VALUE`` of ``--velocity-option``: the value a whole number or a real one."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"must be KEY=VALUE (L=500, substeps=4, "
                                         f"noise_std=1e-4), got {text!r}")
    for convert in (int, float):
        try:
            return key, convert(value)
        except ValueError:
            pass
    raise argparse.ArgumentTypeError(f"{key}: must be a number, got {value!r}")


def _configure_design(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", metavar="MODEL", nargs="?",
                   help="an MJCF (.xml) or URDF (.urdf) file, or a robot of the catalogue "
                        "(panda, ur5, iiwa; the same as --robot NAME); needs pip install "
                        "'tdcontrol[robots]'")
    add_robot(p, "the plant by name instead of MODEL: two-link (the paper's arm) or a robot of "
                 "the catalogue (panda, ur5, iiwa), as run --robot takes it")
    p.add_argument("--dt", type=positive_float, required=True, metavar="SECONDS",
                   help="control sample period [s] (0.02 for 50 Hz)")
    add_out_option(p, "where to write design.toml, design.png and report.md (default: "
                      "tdcontrol-design-<model name>)")
    p.add_argument("--trajectory", metavar="FILE.toml",
                   help="the verification reference: a run file's [trajectory] table or a "
                        "file with one (default: slow sinusoids about the home configuration, "
                        "inside the joint limits)")
    p.add_argument("--duration", type=positive_float, metavar="SECONDS",
                   help="of the verification [s] (default: 10, or the trajectory's end)")
    add_controller_option(p, "the law of the run file (default: the compared law that tracks "
                             "best after 1 s without sitting at a torque limit)",
                          model_free=True, metavar=None)
    p.add_argument("--compare", nargs="+", choices=_CONTROLLERS, default=["tdc", "antsm"],
                   metavar="NAME", help="the laws verified (default: tdc antsm)")
    p.add_argument("--criterion", choices=("poles", "norm"), default="poles",
                   help="what suggest_M_bar minimises: the sampled-loop poles or the 2-norm")
    p.add_argument("--samples", type=_samples, default=500, metavar="N",
                   help=f"configurations sampled for M_bar, 1 to {MAX_SAMPLES} (default: 500)")
    p.add_argument("--latency-samples", type=_latency, default=0, metavar="D",
                   help="the robot loop's latency in whole samples (measurement plus "
                        "actuation): M_bar is chosen for it and the verification runs with it "
                        "(default: 0)")
    p.add_argument("--joints", nargs="+", metavar="NAME",
                   help="the arm's joints in the model file (default: the joints its "
                        "actuators drive)")
    p.add_argument("--tolerance", type=positive_float, default=math.degrees(DEFAULT_TOLERANCE),
                   metavar="DEG",
                   help="the RMSE over t >= 1 s each joint must meet [deg] (default: 1)")
    p.add_argument("--velocity", choices=VELOCITY_ESTIMATORS, default="difference",
                   help="the controllers' velocity and acceleration estimator "
                        "(docs/estimators.md): difference (default), levant or kalman. M_bar "
                        "and the delay margin come from the analysis of that estimator; "
                        "levant has no linear model, so with it M_bar is chosen for "
                        "differences and only the verification judges it. The run file does "
                        "not carry it")
    p.add_argument("--velocity-option", type=_velocity_option, action="append", default=[],
                   metavar="KEY=VALUE", dest="velocity_options",
                   help="an option of the estimator, repeatable: L=, substeps= (levant), "
                        "jerk_psd=, noise_std= (kalman)")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when the verdict is 'not met'")


def _model(args):
    """What ``design`` is given: the model file or robot name of MODEL or ``--robot`` (the
    two-link arm as a plant object), and the name of the default output folder."""
    from ..plants.robots import TWO_LINK

    if args.model is not None and args.robot is not None:
        raise UsageError(f"design: give MODEL or --robot NAME, not both (got {args.model!r} "
                         f"and --robot {args.robot})")
    if args.model is None and args.robot is None:
        raise UsageError("design: give MODEL (an MJCF or URDF file) or --robot NAME "
                         "(two-link, panda, ur5, iiwa)")
    name = args.robot if args.robot is not None else args.model
    if name == TWO_LINK:
        from ..plants import TwoLinkArm

        return TwoLinkArm(), TWO_LINK
    return name, Path(name).stem


def _run_design(args) -> int:
    from ..studies.design import design

    model, stem = _model(args)
    trajectory = None
    if args.trajectory is not None:
        from ..cases.run_files import read_trajectory
        from ..studies.design import load_plant

        trajectory = read_trajectory(args.trajectory,
                                     load_plant(model, args.dt, args.joints)[0].n)
    d = design(model, args.dt, trajectory=trajectory, duration=args.duration,
               controller=args.controller, compare=args.compare,
               out=args.out or default_out("design", stem),
               n_samples=args.samples, criterion=args.criterion,
               latency_samples=args.latency_samples, joints=args.joints,
               tolerance=math.radians(args.tolerance), velocity=args.velocity,
               velocity_options=dict(args.velocity_options) or None)
    for line in d.warnings:
        print(f"tdcontrol: warning: {line}", file=sys.stderr)
    sug, vd = d.suggestion, d.verdict
    say(args, f"{d.name}: {d.plant.n} joints ({', '.join(d.joint_names)}) at dt = {d.dt:g} s, "
              f"latency {d.latency_samples} sample(s)"
              + (f", velocity {d.velocity} {d.velocity_options}" if d.velocity != "difference"
                 else ""))
    say(args, "M_bar [kg m^2]: " + " ".join(f"{x:.5g}" for x in np.ravel(d.M_bar))
          + f"; sampled-loop poles in [{sug.poles[0]:.4f}, {sug.poles[1]:.4f}], worst "
            f"{sug.worst_pole:.4f}; predicted delay margin {vd.delay_margin.samples} samples"
          + (f" (analysis of velocity {d.analysis_velocity})" if d.velocity != "difference"
             else ""))
    if not d.analysed:
        from ..studies.design import LEVANT_NOTE

        say(args, f"note: {LEVANT_NOTE}")
    for name, rec in d.verification.items():
        rmse = " / ".join(f"{math.degrees(x):.3g}" for x in rec["rmse"])
        say(args, f"  {name:6s} {rec['status']:8s} RMSE [deg] {rmse}; at a torque limit in "
              f"{100 * rec['saturation']:.1f} % of the samples")
    say(args, f"verdict: {vd.text} ({d.controller}, RMSE over t >= 1 s within "
              f"{args.tolerance:g} deg on every joint)" + (f": {vd.reason}" if vd.reason else ""))
    for j in vd.joints:
        if not j.met:
            say(args, f"  {j.name}: not met, {j.reason}")
    for advice in vd.advice:
        say(args, f"  try: {advice}")
    say(args, f"chose {d.controller}; wrote {', '.join(str(p) for p in d.files.values())} "
          f"in {d.wall_time:.1f} s")
    emit(args, {"command": "design", "model": d.name, "n": d.plant.n, "dt_s": d.dt,
                "M_bar": np.ravel(d.M_bar).tolist(), "poles": list(sug.poles),
                "worst_pole": sug.worst_pole, "condition": sug.value,
                "controller": d.controller, "verdict": vd.to_dict(),
                **({"velocity": d.velocity, "velocity_options": d.velocity_options,
                    "mbar_velocity": d.analysis_velocity}
                   if d.velocity != "difference" else {}),
                "warnings": list(d.warnings), "verification": d.verification,
                "files": d.files, "wall_time_s": d.wall_time})
    if d.verification[d.controller]["status"] != "ok":
        return EXIT_DIVERGED
    return EXIT_FAILED if args.strict and not vd.met else EXIT_OK


COMMAND = Command(
    "design", "choose M_bar and gains for a new robot and verify them",
    "Load MODEL or --robot NAME (its actuated joints; the model's integrator and timestep), choose "
    "M_bar for the sampled loop (tdcontrol.analysis.suggest_M_bar), take the default gains for --dt"
    " (tdcontrol.controllers.gains_for_dt, L = dt, the model's torque limits as tau_max), predict "
    "the delay margin of the TDE loop, simulate TDC and ANTSM along a trajectory inside the joint "
    "limits with the latency given, judge every joint against --tolerance (verdict 'met' or 'not "
    "met', the reason and what to try), and write DIR/design.toml (tdcontrol run --config accepts "
    "it, with every law's gains: --controller switches), DIR/design.png and DIR/report.md. Exit "
    "status 1 if the chosen law's verification diverged, or with --strict if the verdict is 'not "
    "met'.",
    _configure_design, _run_design)
