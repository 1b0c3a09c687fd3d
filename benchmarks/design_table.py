"""``tdcontrol.studies.design`` on five arms at three sample rates and three latencies: the
predicted delay margin of the suggested ``M_bar``, the verification of TDC and ANTSM with the
default gains (the worst joint's RMSE over t >= 1 s), the verdict and the wall time of each
design.

Arms: the Panda, the UR5 and the iiwa of ``tdcontrol.plants.robots``, Unitree's Z1 arm (a URDF
of ``example-robot-data`` that tdcontrol has no entry for, its gripper left out with
``joints=``) and the paper's two-link arm.

    python benchmarks/design_table.py [--seconds 10] [--rates 1000 200 50] [--latencies 0 1 2]

Prints a Markdown table. Each design chooses ``M_bar`` for the latency given and simulates it
with that measurement delay, from a model-free start (``tau(-1) = 0``) along the default
trajectory of ``design`` (slow sinusoids about the home configuration); the verdict is
``design``'s (every joint within 1 degree RMSE after the first second).
"""

from __future__ import annotations

import argparse
import math
import time

import tdcontrol as tc
from tdcontrol.plants import robots
from tdcontrol.studies.design import design

Z1_JOINTS = [f"joint{i}" for i in range(1, 7)]


def arms() -> dict:
    """Name -> (model argument of :func:`~tdcontrol.studies.design.design`, joints)."""
    out = {name: (name, None) for name in ("panda", "ur5", "iiwa")}
    z1 = robots.data_dir() / "z1_description" / "urdf" / "z1.urdf"
    if z1.is_file():
        out["z1 (urdf)"] = (str(z1), Z1_JOINTS)
    out["two-link"] = (tc.paper.arm(), None)
    return out


def row(name, model, joints, rate, latency, seconds) -> str:
    dt = 1.0 / rate
    start = time.perf_counter()
    d = design(model, dt, duration=seconds, latency_samples=latency, joints=joints)
    wall = time.perf_counter() - start
    margin = d.verdict.delay_margin
    cells = [name, f"{rate:g}", str(latency),
             f"{margin.samples}{'+' if margin.at_limit else ''}"]
    for law in ("tdc", "antsm"):
        rec = d.verification[law]
        worst = max(x if x is not None else math.inf for x in rec["rmse_after_1s"])
        status = "" if rec["status"] == "ok" else " (diverged)"
        cells.append(f"{math.degrees(worst):.3g}{status}")
    cells += [d.controller, d.verdict.text, f"{wall:.1f}"]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[1000.0, 200.0, 50.0])
    parser.add_argument("--latencies", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    print("| arm | rate [Hz] | latency [samples] | delay margin [samples] | "
          "TDC worst RMSE t>=1s [deg] | ANTSM worst RMSE t>=1s [deg] | chosen | verdict | "
          "design [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, (model, joints) in arms().items():
        for rate in args.rates:
            for latency in args.latencies:
                print(row(name, model, joints, rate, latency, args.seconds), flush=True)


if __name__ == "__main__":
    main()
