"""``tdcontrol robustness``: every law against a ladder of each plant effect, and where each
law breaks (:mod:`tdcontrol.studies.robustness`)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import MissingDependency, ParameterError
from ._common import (
    EXIT_OK,
    Command,
    add_formats,
    add_robot,
    default_out,
    emit,
    nonnegative_int,
    positive_float,
    progress,
    say,
    text_table,
)
from ._options import add_out_option

#: As tdcontrol.studies.robustness.EFFECTS (not imported: the command's start-up time; a test
#: checks that they agree).
EFFECTS = ("friction", "quantisation", "lag", "latency", "noise", "payload")
#: As tdcontrol.studies.robustness.DEFAULT_DURATION [s].
DEFAULT_DURATION = 5.0


def _configure(p: argparse.ArgumentParser) -> None:
    add_robot(p, "the plant: two-link (the paper's case 1, no MuJoCo needed) or panda, ur5, "
                 "iiwa (the robot's scenario without its payload and noise, MuJoCo: needs pip "
                 "install 'tdcontrol[robots]'; the plant effects friction, quantisation and "
                 "lag are recorded as not run where the plant refuses them)",
              default="two-link")
    add_out_option(p, "where to write robustness.csv, robustness.md, robustness.json and "
                      "robustness.png (default: tdcontrol-robustness-<robot>)")
    p.add_argument("--duration", type=positive_float, metavar="SECONDS",
                   help=f"simulated time of every run [s] (default: {DEFAULT_DURATION:g})")
    p.add_argument("--controllers", metavar="A,B",
                   help="the laws, comma-separated registry names (default: every joint-space "
                        "law, the comparison baselines included)")
    p.add_argument("--effects", metavar="A,B",
                   help="the ladders, comma-separated, of " + ", ".join(EFFECTS)
                        + " (default: all)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the measurement noise of the noise ladder")
    add_formats(p)


def _names(option: str, text: str | None, allowed, what: str):
    """The comma-separated names of ``option`` (None: not given), each one of ``allowed``."""
    from .. import _validate as v

    if text is None:
        return None
    names = [x.strip() for x in text.split(",")]
    for name in names:
        if not name or name not in allowed:
            hint = v.closest(name, allowed) if name else None
            raise ParameterError(
                f"robustness {option}: unknown {what} {name!r}"
                + (f" (did you mean {hint!r}?)" if hint else "")
                + f"; valid: {', '.join(allowed)}",
                owner="robustness", name=option.lstrip("-"), value=name)
    return list(dict.fromkeys(names))


def _run(args) -> int:
    from ..studies import robustness as rs

    controllers = _names("--controllers", args.controllers, rs.default_controllers(),
                         "controller")
    effects = _names("--effects", args.effects, rs.EFFECTS, "effect")
    out = Path(args.out) if args.out is not None else default_out("robustness", args.robot)
    bar = progress(args)
    start = time.perf_counter()
    try:
        study = rs.robustness(args.robot, controllers=controllers, effects=effects,
                              duration=args.duration, seed=args.seed, progress=bar)
    except MissingDependency as exc:
        raise MissingDependency(f"robustness --robot {args.robot}: {exc}") from exc
    finally:
        bar.close()
    paths = study.write(out, formats=args.formats)
    elapsed = time.perf_counter() - start
    doc = study.to_dict()
    effects = list(study.ladders)
    rows = [[law, *[rs.break_text(doc, law, e) for e in effects]] for law in study.controllers]
    where = ("the two-link arm (case 1)" if study.scenario is None
             else f"{study.robot} ({study.scenario})")
    runs = len(study.controllers) * (1 + sum(len(x.levels) - 1 for x in study.ladders.values()))
    say(args, f"robustness on {where}, {study.duration:g} s runs: where each law breaks (RMSE "
              f"> {study.threshold:g} x its ideal RMSE, or diverged)")
    say(args, text_table(rows, ["controller", *effects]))
    say(args)
    for line in rs.winner_lines(doc):
        say(args, "- " + line.replace("**", ""))
    say(args)
    written = [paths["csv"], paths["md"], paths["json"], *paths["figures"]]
    say(args, f"{runs} runs in {study.wall_time:.1f} s, {elapsed:.1f} s in all; wrote "
              + ", ".join(p.name for p in written) + f" in {out}")
    emit(args, {"command": "robustness", "out": out,
                "files": {"csv": paths["csv"], "md": paths["md"], "json": paths["json"],
                          "figures": paths["figures"]},
                **doc, "elapsed_s": elapsed})
    return EXIT_OK


COMMAND = Command(
    "robustness", "run every law against a ladder of each plant effect and find where it breaks",
    "Run every law (the TDC family, computed torque and the comparison baselines) on the "
    "two-link arm (the paper's case 1, 5 s) or a robot's scenario, first on the ideal plant, "
    "then on increasing levels of each effect: Stribeck friction with stiction, encoder "
    "quantisation, actuator lag, measurement latency, position noise and an unknown payload "
    "(docs/robustness.md gives the levels and their units). Writes DIR/robustness.csv (one row "
    "per law, effect and level: RMSE, saturation, torque total variation), DIR/robustness.md "
    "(where each law breaks, which law wins where, the RMSE at every level), "
    "DIR/robustness.json (the --json document) and DIR/robustness.png. A law breaks at the "
    "first level whose RMSE exceeds 10 times its ideal RMSE, or whose run diverged; a "
    "divergence is a result, not a failure (exit status 0).",
    _configure, _run)
