"""``tdcontrol check-mbar``: the TDE stability condition of ``M_bar`` on an arm."""

from __future__ import annotations

import argparse

from ._common import (
    EXIT_FAILED,
    EXIT_OK,
    Command,
    UsageError,
    add_robot,
    emit,
    nonnegative_int,
    real,
)

#: The most configurations ``--samples`` takes: as ``tdcontrol design --samples`` (each costs a
#: mass matrix and an eigenvalue problem; a billion would run for hours or run out of memory).
MAX_SAMPLES = 100_000


def _samples(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 1 <= value <= MAX_SAMPLES:
        raise argparse.ArgumentTypeError(f"must be from 1 to {MAX_SAMPLES}, got {value}")
    return value


def _configure_check_mbar(p: argparse.ArgumentParser) -> None:
    add_robot(p, "two-link (the paper's arm, tdcontrol.TwoLinkArm), or a MuJoCo arm: "
                 "panda, ur5, iiwa (needs pip install 'tdcontrol[robots]')", required=True)
    p.add_argument("--M-bar", nargs="+", metavar="VALUE", dest="M_bar",
                   help="the M_bar to check [kg m^2]: one value (times the identity) or one "
                        "per joint (default: the suggested diagonal)")
    p.add_argument("--samples", type=_samples, default=1000, metavar="N",
                   help=f"configurations sampled uniformly, 1 to {MAX_SAMPLES} (default: "
                        "1000)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the sampling (default: 0)")
    p.add_argument("--margin", type=real, default=0.02, metavar="M",
                   help="the suggestion aims at a condition of 1 - M (default: 0.02)")
    p.add_argument("--bounds", nargs="+", metavar="B",
                   help="where to sample: 'limits' (the joint limits, [-pi, pi] where there "
                        "are none; the default), 'scenario' (the box the via points of the "
                        "robot's scenario span plus 0.2 rad, where that scenario chooses its "
                        "M_bar), a scenario name, or two numbers per joint LO1 HI1 LO2 HI2 ... "
                        "[rad]")
    p.add_argument("--measure", choices=("norm", "spectral"), default="norm",
                   help="norm: ||I - M^-1 M_bar||_2, the paper's sufficient condition; "
                        "spectral: its spectral radius (default: norm)")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when the TDE condition fails (for scripts and CI)")


def _numbers(tokens, what: str) -> list[float]:
    out = []
    for token in tokens:
        for part in token.replace(",", " ").split():
            try:
                out.append(float(part))
            except ValueError:
                raise UsageError(f"check-mbar: {what} must be numbers, got {part!r}") from None
    if not out:
        raise UsageError(f"check-mbar: {what} needs at least one number")
    return out


def _mbar_plant(robot: str):
    """The plant of ``robot``, a name of :data:`tdcontrol.plants.robots.ARMS` (``--robot``
    checked it)."""
    from ..plants import robots
    from ..plants.two_link import TwoLinkArm

    return TwoLinkArm() if robot == robots.TWO_LINK else robots.load(robot)


def _mbar_bounds(tokens, robot: str, plant):
    """``(bounds or None, description)`` from ``--bounds``."""
    import numpy as np

    from ..cases import scenarios

    if not tokens or tokens == ["limits"]:
        has = getattr(plant, "joint_limits", None) is not None
        return None, "the joint limits" if has else "[-pi, pi] per joint"
    if len(tokens) == 1 and not tokens[0].lstrip("+-").replace(".", "").isdigit():
        word = tokens[0]
        own = [n for n, spec in scenarios.SCENARIO_SPECS.items() if spec.robot == robot]
        if word == "scenario":
            if not own:
                raise UsageError(f"check-mbar: robot {robot!r} has no scenario; give "
                                  "--bounds limits or two numbers per joint")
            word = own[0]
        if word not in scenarios.SCENARIO_SPECS:
            raise UsageError(f"check-mbar: --bounds must be 'limits', 'scenario', a scenario "
                              f"({', '.join(scenarios.SCENARIO_SPECS)}) or numbers, got "
                              f"{word!r}")
        if word not in own:
            raise UsageError(f"check-mbar: scenario {word!r} is not on robot {robot!r}")
        return scenarios.scenario_bounds(word), f"the box of scenario {word}"
    values = _numbers(tokens, "--bounds")
    if len(values) != 2 * plant.n:
        raise UsageError(f"check-mbar: --bounds takes two numbers per joint ({2 * plant.n} "
                          f"for {robot}), got {len(values)}")
    return np.array(values).reshape(plant.n, 2), "the given bounds"


def _run_check_mbar(args) -> int:
    import numpy as np

    from ..analysis import suggest_M_bar, tde_condition

    plant = _mbar_plant(args.robot)
    bounds, where = _mbar_bounds(args.bounds, args.robot, plant)
    opts = {"n_samples": args.samples, "seed": args.seed, "bounds": bounds,
            "measure": args.measure}
    # The suggestion minimises the measure reported: the guarded 2-norm for "norm", the
    # sampled-loop poles (whose worst is the spectral radius) for "spectral".
    sug = suggest_M_bar(plant, margin=args.margin,
                        criterion="norm" if args.measure == "norm" else "poles", **opts)
    if args.M_bar is None:
        cond, source = sug.condition, "suggestion"
    else:
        values = _numbers(args.M_bar, "--M-bar")
        cond = tde_condition(plant, values[0] if len(values) == 1 else values, **opts)
        source = "given"
    M = np.asarray(cond.M_bar)
    diagonal = bool(np.array_equal(M, np.diag(np.diag(M))))
    lo_hi = (np.asarray(bounds) if bounds is not None else
             np.stack([cond.samples.min(axis=0), cond.samples.max(axis=0)], axis=1))
    doc = {
        "robot": args.robot, "n": plant.n, "measure": args.measure, "samples": args.samples,
        "seed": args.seed, "region": where,
        "bounds": np.asarray(bounds).tolist() if bounds is not None else None,
        "M_bar": {"source": source, "matrix": M.tolist(),
                  "diagonal": np.diag(M).tolist() if diagonal else None},
        "condition": cond.value, "ok": cond.ok, "q_worst": cond.q_worst.tolist(),
        "suggestion": {"M_bar": np.asarray(sug.M_bar).tolist(), "value": sug.value,
                       "margin": args.margin, "target": sug.target, "ok": sug.ok,
                       "poles": list(sug.poles), "worst_pole": sug.worst_pole},
    }
    status = EXIT_FAILED if args.strict and not cond.ok else EXIT_OK
    if args.json or args.quiet:
        emit(args, doc)
        return status
    symbol = "||I - M(q)^-1 M_bar||_2" if args.measure == "norm" else "rho(I - M(q)^-1 M_bar)"
    fmt = " ".join
    print(f"TDE condition on {args.robot} ({plant.n} joints): {args.samples} configurations "
          f"(seed {args.seed}) drawn in {where}")
    if bounds is None and where != "the given bounds":
        print("  sampled range [rad]: " + fmt(f"[{a:.3g}, {b:.3g}]" for a, b in lo_hi))
    label = "the suggestion" if source == "suggestion" else "given"
    values = np.diag(M) if diagonal else M.ravel()
    print(f"M_bar ({label}{'' if diagonal else ', full matrix, row by row'}) [kg m^2]: "
          + fmt(f"{x:.5g}" for x in values))
    verdict = ("below 1: the TDE condition holds on every sample" if cond.ok else
               "not below 1: the TDE condition fails")
    print(f"max_q {symbol} = {cond.value:.6f}, {verdict}")
    print("worst configuration q [rad]: " + fmt(f"{x:.4f}" for x in cond.q_worst))
    met = ("meets it" if sug.ok else "does not meet it; no diagonal does better here")
    print("suggested diagonal M_bar [kg m^2]: " + fmt(f"{x:.5g}" for x in sug.M_bar)
          + f" (measure {sug.value:.6f}; sampled-loop poles in [{sug.poles[0]:.4f}, "
          f"{sug.poles[1]:.4f}], target 1 - {args.margin:g} = {sug.target:g}: {met})")
    print("a sampled maximum is a lower bound of the maximum over the whole region: use "
          "enough samples")
    return status


COMMAND = Command(
    "check-mbar", "check the TDE stability condition of M_bar on an arm",
    "Evaluate max_q ||I - M(q)^-1 M_bar||_2 over sampled configurations for a given "
    "M_bar (default: the suggestion), print the diagonal M_bar suggested by "
    "tdcontrol.analysis.suggest_M_bar (minimising the measure shown, every sampled-loop pole "
    "above -0.5) with its pole range, whether the condition is below 1 and the worst "
    "configuration. Works on the paper's two-link arm without MuJoCo. Exit status 0 "
    "either way (read 'ok' in the --json output), or 1 with --strict when the condition "
    "fails.",
    _configure_check_mbar, _run_check_mbar)
