"""``tdcontrol rt-check``: how a Python real-time loop behaves on this machine
(:func:`tdcontrol.deploy.rt_check`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import (
    EXIT_OK,
    Command,
    add_robot,
    positive_float,
    positive_int,
    say,
)
from ._options import add_controller_option


def _configure(p: argparse.ArgumentParser) -> None:
    add_controller_option(p, "tdc, ntsm, cntsm or antsm, with its default gains at dt = L = 1 / "
                             "HZ", model_free=True, default="antsm")
    p.add_argument("--joints", type=positive_int, default=2, metavar="N",
                   help="2: the two-link arm (compiled); 6: ur5, 7: panda (MuJoCo, needs pip "
                        "install 'tdcontrol[robots]')")
    add_robot(p, "two-link or a robot (panda, ur5, iiwa) instead of the one --joints picks",
              option="--plant")
    p.add_argument("--rate", type=positive_float, default=1000.0, metavar="HZ",
                   help="loop rate [Hz]")
    p.add_argument("--duration", type=positive_float, default=5.0, metavar="SECONDS",
                   help="how long to run [s]")
    p.add_argument("--realtime", action="store_true",
                   help="ask for SCHED_FIFO (priority 80) and mlockall; what is not permitted "
                        "is reported")
    p.add_argument("--figure", type=Path, metavar="FILE.png",
                   help="write the histograms of the period and the step latency")
    p.add_argument("--json", action="store_true",
                   help="print one JSON document: period_us, step_us, cycle_us (p50, p99, "
                        "p99.9, max), missed, what ran")


def _run(args) -> int:
    from ..deploy import rt_check

    result = rt_check(args.controller, n=args.joints, rate=args.rate, duration=args.duration,
                      plant=args.plant, realtime=args.realtime)
    if args.figure is not None:
        from ..plotting import rt_check_figure, save_figure

        figure = args.figure.with_suffix("") if args.figure.suffix == ".png" else args.figure
        save_figure(rt_check_figure(result), figure, formats=("png",))
    if args.json:
        print(result.to_json())
    else:
        say(args, result.text())
    return EXIT_OK


COMMAND = Command(
    "rt-check", "time a controller in a Python real-time loop against a plant in lockstep",
    "Run the controller at --rate Hz for --duration seconds against a plant stepped in "
    "lockstep (the two-link arm, or a MuJoCo robot), waiting for each deadline on the "
    "monotonic clock (sleep, then spin). Reports the loop period and the Controller.step "
    "latency (p50, p99, p99.9, max, in microseconds) and the deadline misses (a torque ready "
    "more than one period after its deadline). A measurement of this machine at this moment, "
    "not a property of tdcontrol.",
    _configure, _run)
