"""``tdcontrol.studies.design`` on four arms at three sample rates: the suggested ``M_bar``, its
predicted worst acceleration-error pole, and the verification of TDC and ANTSM with the default
gains for the rate (RMSE, share of samples at a torque limit), with the wall time of each design.

Arms: the Panda and the UR5 of ``tdcontrol.plants.robots``, gymnasium's Pusher-v5 arm (a model file
we did not write; needs the ``gym`` extra, skipped without it) and the paper's two-link arm.

    python benchmarks/design_table.py [--seconds 10] [--rates 1000 200 50]

Prints a Markdown table. The verification is a model-free start (``tau(-1) = 0``) along the
default trajectory of ``design`` (slow sinusoids about the home configuration); the RMSE is over
the whole run, in degrees, the root mean square over the joints.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import tdcontrol as tc
from tdcontrol.studies.design import design


def arms() -> dict:
    """Name -> model argument of :func:`tdcontrol.studies.design.design`."""
    out = {"panda": "panda", "ur5": "ur5"}
    try:
        import gymnasium

        out["gym pusher"] = str(Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"
                                / "pusher_v5.xml")
    except ImportError:
        pass
    out["two-link"] = tc.paper.arm()
    return out


def row(name, model, rate, seconds, criterion="poles") -> str:
    dt = 1.0 / rate
    with tempfile.TemporaryDirectory() as tmp:
        out = None if isinstance(model, tc.Plant) and not isinstance(model, tc.TwoLinkArm) \
            else Path(tmp) / "design"
        start = time.perf_counter()
        d = design(model, dt, duration=seconds, out=out, criterion=criterion)
        wall = time.perf_counter() - start
    cells = [name, f"{rate:g}", "[" + ", ".join(f"{x:.3g}" for x in d.M_bar) + "]",
             f"{d.suggestion.worst_pole:.3f}",
             f"[{d.suggestion.poles[0]:.2f}, {d.suggestion.poles[1]:.2f}]"]
    for law in ("tdc", "antsm"):
        rec = d.verification[law]
        rmse = np.degrees(np.sqrt(np.mean(np.square(rec["rmse"]))))
        status = "" if rec["status"] == "ok" else " (diverged)"
        cells += [f"{rmse:.3g}{status}", f"{100 * rec['saturation']:.1f}"]
    cells += [d.controller, f"{wall:.1f}"]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[1000.0, 200.0, 50.0])
    parser.add_argument("--criterion", choices=("poles", "norm"), default="poles",
                        help="what suggest_M_bar minimises")
    args = parser.parse_args()
    print("| arm | rate [Hz] | M_bar [kg m^2] | worst pole | poles | TDC RMSE [deg] | "
          "TDC sat. [%] | ANTSM RMSE [deg] | ANTSM sat. [%] | chosen | design [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, model in arms().items():
        for rate in args.rates:
            print(row(name, model, rate, args.seconds, args.criterion), flush=True)


if __name__ == "__main__":
    main()
