"""``tdcontrol rt-check``: how a Python real-time loop behaves on this machine
(:func:`tdcontrol.deploy.rt_check`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import (
    EXIT_FAILED,
    EXIT_OK,
    PROG,
    Command,
    UsageError,
    add_robot,
    exportable,
    exportable_controllers,
    positive_float,
    positive_int,
    robot_joints,
    say,
)
from ._options import add_controller_option

MAX_SAMPLES = 1_000_000  # as tdcontrol.deploy.rt_check.MAX_SAMPLES (checked before the run)
MAX_RATE = 1e5  # as rt_check's bound on rate
#: The figure's name inside a directory given to --figure.
FIGURE_NAME = "rt-check.png"
#: The joint counts --joints picks a plant for (as tdcontrol.deploy.rt_check's).
_BY_JOINTS = (2, 6, 7)
#: --space (as tdcontrol.deploy.rt_check.SPACES).
SPACES = ("joint", "task")
#: The controllers --space task builds (as tdcontrol.deploy.rt_check.TASK_CONTROLLERS).
_TASK = ("antsm", "cntsm", "ntsm", "tdc")


def _configure(p: argparse.ArgumentParser) -> None:
    add_controller_option(p, f"{', '.join(exportable_controllers())} (the model-free "
                             "controllers, as export-c), with its default gains at dt = 1 / HZ "
                             "(and L = dt for a law with a TDE)", type=exportable,
                          choices=exportable_controllers(), default="antsm")
    p.add_argument("--space", choices=SPACES, default="joint",
                   help="joint (default), or task: the controller's task-space form (antsm, "
                        "cntsm, ntsm, tdc), its compiled step timed along the end effector's "
                        "path of the task-space cases (two-link: case1-cartesian's; a robot: "
                        "panda-circle's circle through its home pose); reports the task error "
                        "[m] and whether the compiled step ran")
    p.add_argument("--joints", type=positive_int, metavar="N",
                   help="2: the two-link arm (compiled); 6: ur5, 7: panda (MuJoCo, needs pip "
                        "install 'tdcontrol[robots]'); with --robot it must match the robot's "
                        "joints (default: 2, or the robot's)")
    add_robot(p, "the plant: two-link or a robot of the catalogue (panda, ur5, iiwa) instead "
                 "of the one --joints picks (--plant NAME: the same)", "--robot", "--plant",
              dest="robot")
    p.add_argument("--rate", type=positive_float, default=1000.0, metavar="HZ",
                   help="loop rate [Hz]")
    p.add_argument("--duration", type=positive_float, default=5.0, metavar="SECONDS",
                   help=f"how long to run [s]; at most {MAX_SAMPLES} samples (duration times "
                        "rate)")
    p.add_argument("--realtime", action="store_true",
                   help="ask for SCHED_FIFO (priority 80) and mlockall; what is not permitted "
                        "is reported")
    p.add_argument("--figure", type=Path, metavar="FILE.png",
                   help="write the histograms of the period and the step latency to FILE.png "
                        f"(.png added when there is no suffix), or to DIR/{FIGURE_NAME} when "
                        "given an existing directory")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when any deadline was missed (or the run stopped early)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON document: period_us, step_us, cycle_us (p50, p99, "
                        "p99.9, max), missed, what ran (with --space task also task_error_m: "
                        "rms, max, final [m], and compiled_step)")


def _figure_target(path: Path) -> Path:
    """Where ``--figure`` writes (``DIR/rt-check.png`` for an existing directory), checked
    before the run: a suffix other than .png, or a folder that is a file, is a usage error."""
    if path.is_dir():
        return path / FIGURE_NAME
    if path.suffix not in ("", ".png"):
        raise UsageError(f"rt-check: --figure writes a PNG: give FILE.png or a directory, got "
                         f"{str(path)!r}")
    target = path.with_suffix(".png")
    for parent in target.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"rt-check: --figure {str(path)!r}: {str(parent)!r} is not "
                                 "a directory")
            break
    return target


def _run(args) -> int:
    # Checked before anything is imported or run: a run of 1e9 s would allocate its arrays
    # for minutes, then fail.
    if args.rate <= MAX_RATE and round(args.duration * args.rate) > MAX_SAMPLES:
        raise UsageError(f"rt-check: --duration {args.duration:g} at --rate {args.rate:g} Hz "
                         f"is {round(args.duration * args.rate)} samples; at most "
                         f"{MAX_SAMPLES} (--duration <= {MAX_SAMPLES / args.rate:g})")
    if args.robot is not None and args.joints is not None:
        joints = robot_joints(args.robot)
        if args.joints != joints:
            raise UsageError(f"rt-check: --joints {args.joints} does not match --robot "
                             f"{args.robot}, which has {joints} joints (leave --joints out)")
    if args.robot is None and args.joints is not None and args.joints not in _BY_JOINTS:
        raise UsageError(f"rt-check: no plant of the catalogue has {args.joints} joints "
                         f"(two-link: 2, ur5: 6, panda and iiwa: 7); give --joints 2, 6 or 7, "
                         "or --robot NAME")
    if args.space == "task" and args.controller not in _TASK:
        raise UsageError(f"rt-check: --space task takes --controller {', '.join(_TASK)} (the "
                         f"model-free task-space forms), got {args.controller!r}")
    figure = None if args.figure is None else _figure_target(args.figure)
    from ..deploy import rt_check

    result = rt_check(args.controller, n=args.joints, rate=args.rate, duration=args.duration,
                      plant=args.robot, realtime=args.realtime, space=args.space)
    if figure is not None:
        from ..plotting import rt_check_figure, save_figure

        save_figure(rt_check_figure(result), figure, formats=("png",))
    if args.json:
        print(result.to_json())
    else:
        say(args, result.text())
    if result.status != "ok":
        say(args, f"{PROG}: warning: rt-check {result.verdict()}", file=sys.stderr)
        return EXIT_FAILED
    if args.strict and result.missed:
        say(args, f"{PROG}: rt-check --strict: {result.missed} of {result.samples} deadlines "
                  "missed", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


COMMAND = Command(
    "rt-check", "time a controller in a Python real-time loop against a plant in lockstep",
    "Run the controller at --rate Hz for --duration seconds against a plant stepped in "
    "lockstep (the two-link arm, or a MuJoCo robot), waiting for each deadline on the "
    "monotonic clock (sleep, then spin). Reports the loop period and the Controller.step "
    "latency (p50, p99, p99.9, max, in microseconds) and the deadline misses (a torque ready "
    "more than one period after its deadline); the first line's verdict says whether every "
    "sample ran and how many deadlines were missed. With --space task the controller's "
    "task-space form tracks a Cartesian path and the task error [m] is reported too. Exit "
    "status 1 if the run stopped early "
    "(the plant state became non-finite), or with --strict if any deadline was missed. A "
    "measurement of this machine at this moment, not a property of tdcontrol.",
    _configure, _run)
