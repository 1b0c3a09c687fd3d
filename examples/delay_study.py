"""Where does time delay estimation degrade? Tracking RMSE against the loop delay.

Every controller runs on the paper's case 1 (the two-link arm) and on the Panda payload scenario
with a measurement delay of 0 to 10 samples (the controller sees an older position: a sensor
bus, a filter) and, separately, with an actuation delay of 0 to 10 samples (the torque acts
later: a drive, a fieldbus). The TDE of eq. (4) assumes that the torque it subtracts,
``tau(k - L)``, is the one that produced the acceleration it measures, ``ddq(k - L)``; a delay
the controller does not know breaks that pairing, so the TDE's error grows with the delay.

Usage::

    python examples/delay_study.py --out delay-study          # everything (minutes)
    python examples/delay_study.py --out delay-study --quick  # case 1 only, delays 0, 2, 5, 10

Writes ``delay_study.csv`` (one row per run), ``delay_study.json`` and one figure per problem
and kind of delay (``delay_<problem>_<kind>.png``). The RMSE is over all joints and samples,
``sqrt(mean_j rmse_j^2)`` [rad]; a run that diverged is NaN (a cross in the figure).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

from tdcontrol import plotting
from tdcontrol.cases import paper, scenarios

CONTROLLERS = ("antsm", "cntsm", "ntsm", "tdc", "computed-torque")
KINDS = ("measurement_delay", "actuation_delay")


def overall_rmse(result) -> float:
    """RMSE over every joint and sample [rad]; NaN for a run that did not finish."""
    if not result.ok:
        return math.nan
    per_joint = result.metrics()["rmse"]
    return math.sqrt(sum(x * x for x in per_joint) / len(per_joint))


def run(problem: str, controller: str, kind: str, delay: int):
    if problem == "case1":
        return paper.run(1, controller, **{kind: delay})
    return scenarios.run_scenario(problem, controller, **{kind: delay})


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("delay-study"))
    parser.add_argument("--quick", action="store_true",
                        help="case 1 only, delays 0, 2, 5 and 10")
    args = parser.parse_args(argv)
    delays = [0, 2, 5, 10] if args.quick else list(range(11))
    problems = ["case1"] if args.quick else ["case1", "panda-payload"]
    args.out.mkdir(parents=True, exist_ok=True)

    rows, table = [], {}
    for problem in problems:
        for kind in KINDS:
            curves = table.setdefault(problem, {}).setdefault(kind, {})
            for controller in CONTROLLERS:
                curve = curves.setdefault(controller, [])
                for d in delays:
                    # Delay 0 is the same run for both kinds: compute it once.
                    if d == 0 and kind != KINDS[0]:
                        curve.append(table[problem][KINDS[0]][controller][0])
                        continue
                    value = overall_rmse(run(problem, controller, kind, d))
                    curve.append(value)
                    rows.append({"problem": problem, "kind": kind, "controller": controller,
                                 "delay_samples": d, "rmse_rad": value})
                    print(f"{problem:14} {kind:18} {controller:16} d={d:2}  rmse={value:.4g}",
                          flush=True)
            fig = plotting.delay_figure(
                delays, curves, title=f"{problem}: RMSE against {kind.replace('_', ' ')}")
            plotting.save_figure(fig, args.out / f"delay_{problem}_{kind}", formats=("png",))

    with open(args.out / "delay_study.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    doc = {"delays_samples": delays, "dt_s": 1e-3, "rmse_rad": table}
    (args.out / "delay_study.json").write_text(
        json.dumps(doc, indent=2, allow_nan=True) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
