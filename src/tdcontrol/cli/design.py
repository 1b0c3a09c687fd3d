"""``tdcontrol design``: M_bar, gains and a verification for a new robot, as a run file."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ._common import (
    EXIT_DIVERGED,
    EXIT_OK,
    Command,
    default_out,
    emit,
    model_free_controllers,
    positive_float,
    positive_int,
    say,
)
from ._options import add_controller_option, add_out_option

_CONTROLLERS = model_free_controllers()


def _configure_design(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", metavar="MODEL",
                   help="an MJCF (.xml) or URDF (.urdf) file, or a robot of the catalogue "
                        "(panda, ur5, iiwa); needs pip install 'tdcontrol[robots]'")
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
    p.add_argument("--samples", type=positive_int, default=500, metavar="N",
                   help="configurations sampled for M_bar (default: 500)")


def _run_design(args) -> int:
    from ..studies.design import design

    trajectory = None
    if args.trajectory is not None:
        from ..cases.run_files import read_trajectory
        from ..studies.design import load_plant

        trajectory = read_trajectory(args.trajectory, load_plant(args.model, args.dt)[0].n)
    d = design(args.model, args.dt, trajectory=trajectory, duration=args.duration,
               controller=args.controller, compare=args.compare,
               out=args.out or default_out("design", Path(args.model).stem),
               n_samples=args.samples, criterion=args.criterion)
    sug = d.suggestion
    say(args, f"{d.name}: {d.plant.n} joints ({', '.join(d.joint_names)}) at dt = {d.dt:g} s")
    say(args, "M_bar [kg m^2]: " + " ".join(f"{x:.5g}" for x in d.M_bar)
          + f"; sampled-loop poles in [{sug.poles[0]:.4f}, {sug.poles[1]:.4f}], worst "
            f"{sug.worst_pole:.4f}; ||I - M^-1 M_bar||_2 = {sug.value:.4f}")
    for name, rec in d.verification.items():
        rmse = " / ".join(f"{math.degrees(x):.3g}" for x in rec["rmse"])
        say(args, f"  {name:6s} {rec['status']:8s} RMSE [deg] {rmse}; at a torque limit in "
              f"{100 * rec['saturation']:.1f} % of the samples")
    say(args, f"chose {d.controller}; wrote {', '.join(str(p) for p in d.files.values())} "
          f"in {d.wall_time:.1f} s")
    emit(args, {"command": "design", "model": d.name, "n": d.plant.n, "dt_s": d.dt,
                "M_bar": list(d.M_bar), "poles": list(sug.poles), "worst_pole": sug.worst_pole,
                "condition": sug.value, "controller": d.controller,
                "verification": d.verification, "files": d.files,
                "wall_time_s": d.wall_time})
    return EXIT_OK if d.verification[d.controller]["status"] == "ok" else EXIT_DIVERGED


COMMAND = Command(
    "design", "choose M_bar and gains for a new robot and verify them",
    "Load MODEL (its actuated joints; the model's integrator and timestep), choose M_bar for "
    "the sampled loop (tdcontrol.analysis.suggest_M_bar), take the default gains for --dt "
    "(tdcontrol.controllers.gains_for_dt, L = dt, the model's torque limits as tau_max), "
    "check the TDE condition, simulate TDC and ANTSM along a trajectory inside the joint "
    "limits, and write DIR/design.toml (tdcontrol run --config accepts it), DIR/design.png and "
    "DIR/report.md with what was chosen and why, the predicted poles and the verification's "
    "RMSE and saturation. Exit status 1 if the chosen law's verification diverged.",
    _configure_design, _run_design)
