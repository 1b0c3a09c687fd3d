"""The paper's study: the 2-DOF arm, the controller parameters and the three cases of
section 4, exactly as ``NOTES.md`` fixes what the paper leaves open.

>>> from tdcontrol import paper
>>> result = paper.run(1, "antsm")            # case 1, the proposed controller
>>> result = paper.run(2, "cntsm", noise_variant="B", seed=3)

Decisions (each also a parameter of :func:`run`):

* Case 2's noise, "band-limited white noise of power 1e-8 at 1 ms", is Gaussian with
  ``sigma = sqrt(1e-8 / 1e-3) = 3.16e-3`` rad per sample. The paper does not say where it
  enters: variant ``"A"`` (default) adds it to the position that forms ``e`` only, variant
  ``"B"`` also propagates it through the backward differences.
* Case 3's "combined triangular wave with two different speeds" has no formula in the paper:
  both joints follow straight lines through ``CASE3_TIMES`` / ``CASE3_DEGREES`` (15 deg/s, then
  30 deg/s after t = 8 s), for 16 s.
* The plant is continuous: RK4 at 10 substeps per 1 ms sample, torque held between samples.
"""

from __future__ import annotations

import math

import numpy as np

from . import _validate as v
from .controllers import ANTSM, CNTSM, NTSM, TDC, ComputedTorque
from .errors import ParameterError
from .plants.two_link import TwoLinkArm
from .signals import MeasurementNoise, SineDisturbance
from .simulate import Result, simulate
from .trajectories import PiecewiseLinear, QuinticViaPoints

__all__ = [
    "CASES",
    "CONTROLLERS",
    "PAPER_GAINS",
    "ARM_PARAMS",
    "WINDOWS",
    "CASE1_TIMES",
    "CASE1_DEGREES",
    "CASE3_TIMES",
    "CASE3_DEGREES",
    "NOISE_POWER",
    "NOISE_SAMPLE_TIME",
    "arm",
    "trajectory",
    "controller",
    "case_settings",
    "run",
    "OVERRIDES",
]

CASES = (1, 2, 3)
CONTROLLERS = ("antsm", "cntsm", "ntsm", "tdc", "computed-torque")

#: Section 4.1: link lengths [m], masses [kg], gravity [m/s^2], friction [N m s/rad], [N m].
ARM_PARAMS = {"l1": 1.0, "l2": 0.8, "m1": 1.0, "m2": 1.0, "g": 9.8, "Fv": 5.0, "Fc": 5.0}

#: Section 4.2, shared by the three sliding-mode controllers.
PAPER_GAINS = {"k": 1.0, "a": 1.2, "rho1": 2.0, "rho2": 2.0, "beta": 0.5, "eta": 20.0,
               "Delta": 0.002, "K_min": 2.0, "K_max": 10.0, "phi": 0.05, "M_bar": 0.05,
               "L": 1e-3}

#: Table 1: via points of cases 1 and 2 [s], [deg] (both joints).
CASE1_TIMES = (0.0, 3.0, 7.0, 11.0, 15.0)
CASE1_DEGREES = (0.0, 30.0, -30.0, 30.0, 0.0)
#: Case 3 (project assumption): corners of the two-speed triangle wave [s], [deg].
CASE3_TIMES = (0.0, 2.0, 6.0, 8.0, 9.0, 11.0, 13.0, 15.0, 16.0)
CASE3_DEGREES = (0.0, 30.0, -30.0, 0.0, 30.0, -30.0, 30.0, -30.0, 0.0)
#: Case 2: band-limited white noise power [rad^2 s] and its sample time [s].
NOISE_POWER = 1e-8
NOISE_SAMPLE_TIME = 1e-3

#: Zoom windows of Figures 3, 5 and 7 [s], in the paper's order (initial, peak, steady).
WINDOWS = {
    1: ((1.0, 3.0), (6.2, 9.2), (4.1, 6.1)),
    2: ((1.0, 3.0), (6.2, 9.2), (4.1, 6.1)),
    3: ((1.0, 3.0), (6.0, 9.0), (12.0, 15.0)),
}
_DURATION = {1: 15.0, 2: 15.0, 3: 16.0}

_GAIN_NAMES = {
    "antsm": ("k", "a", "rho1", "rho2", "beta", "eta", "Delta", "K_min", "K_max", "K0",
              "adaptive", "phi", "switching", "M_bar", "L", "accel_cutoff", "tau_max"),
    "cntsm": ("k", "a", "rho1", "rho2", "beta", "phi", "M_bar", "L", "accel_cutoff", "tau_max"),
    "ntsm": ("k", "a", "rho2", "phi", "M_bar", "L", "accel_cutoff", "tau_max"),
    "tdc": ("kp", "kd", "M_bar", "L", "accel_cutoff", "tau_max"),
    "computed-torque": ("kp", "kd", "include_friction", "tau_max"),
}
_RUN_NAMES = ("dt", "duration", "substeps", "noise_variant", "noise_sigma", "seed", "velocity",
              "disturbance_amplitude", "disturbance_frequency", "disturbance_phase")
_ARM_NAMES = ("l1", "l2", "m1", "m2", "g", "Fv", "Fc", "payload", "payload_time")
#: Every override :func:`run` accepts.
OVERRIDES = tuple(sorted(set().union(*_GAIN_NAMES.values(), _RUN_NAMES, _ARM_NAMES)))


def arm(**params) -> TwoLinkArm:
    """The paper's 2-DOF arm; any of ``ARM_PARAMS`` (and ``payload``) may be overridden."""
    return TwoLinkArm(**{**ARM_PARAMS, **params})


def trajectory(case: int):
    """The reference of ``case``: quintic via points (1, 2) or the triangle wave (3) [rad]."""
    case = _check_case(case)
    if case in (1, 2):
        pts = np.deg2rad(np.repeat(np.array(CASE1_DEGREES)[:, None], 2, axis=1))
        return QuinticViaPoints(np.array(CASE1_TIMES), pts)
    pts = np.deg2rad(np.repeat(np.array(CASE3_DEGREES)[:, None], 2, axis=1))
    return PiecewiseLinear(np.array(CASE3_TIMES), pts)


def controller(name: str, *, dt: float = 1e-3, model: TwoLinkArm | None = None, **gains):
    """A controller of the study with the paper's gains, any of them overridden by name.

    ``computed-torque`` is handed ``model`` (default: the paper's arm, an exact model).
    """
    name = v.check_choice("paper.controller", "name", name, CONTROLLERS)
    v.check_no_unknown(f"paper.controller({name!r})", gains, _GAIN_NAMES[name])
    n = 2
    if name == "computed-torque":
        return ComputedTorque(arm() if model is None else model, dt=dt, **gains)
    if name == "tdc":
        base = {"M_bar": PAPER_GAINS["M_bar"], "L": PAPER_GAINS["L"]}
        return TDC(n, dt=dt, **{**base, **gains})
    cls = {"antsm": ANTSM, "cntsm": CNTSM, "ntsm": NTSM}[name]
    base = {key: PAPER_GAINS[key] for key in _GAIN_NAMES[name] if key in PAPER_GAINS}
    return cls(n, dt=dt, **{**base, **gains})


def _check_case(case) -> int:
    if isinstance(case, bool) or not isinstance(case, int | np.integer) or case not in CASES:
        raise ParameterError(f"paper.case must be one of 1, 2, 3, got {v.fmt(case)}",
                             owner="paper", name="case", value=case)
    return int(case)


def case_settings(case: int, **overrides) -> dict:
    """The run settings of ``case`` after ``overrides`` (the part of :func:`run` that is not
    the controller): duration, dt, substeps, noise, seed, disturbance."""
    case = _check_case(case)
    s = {"duration": _DURATION[case], "dt": 1e-3, "substeps": 10, "seed": 0,
         "noise_variant": "A", "noise_sigma": math.sqrt(NOISE_POWER / NOISE_SAMPLE_TIME)
         if case == 2 else 0.0, "velocity": "difference", "disturbance_amplitude": 1.0,
         "disturbance_frequency": 0.5, "disturbance_phase": 0.0}
    s.update({k: overrides[k] for k in _RUN_NAMES if k in overrides})
    return s


def run(case: int, controller_name: str, **overrides) -> Result:
    """Simulate one controller on one case of the paper.

    Args:
        case: 1 (smooth quintic), 2 (case 1 with measurement noise), 3 (triangle wave).
        controller_name: ``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"`` or
            ``"computed-torque"``.
        **overrides: any controller parameter by its paper name (``k, a, rho1, rho2, beta, eta,
            Delta, K_min, K_max, phi, M_bar, L``; ``kp, kd``), any arm parameter (``m2``...),
            and ``dt, duration, substeps, noise_variant ("A"/"B"), noise_sigma [rad], seed,
            velocity, disturbance_amplitude [N m], disturbance_frequency [Hz],
            disturbance_phase [rad]``.

    Raises:
        ParameterError: unknown case, controller or override (the valid ones are listed).
    """
    case = _check_case(case)
    name = v.check_choice("paper.run", "controller", controller_name, CONTROLLERS)
    v.check_no_unknown("paper.run", overrides, OVERRIDES, what="override")
    gains = {k: val for k, val in overrides.items() if k in _GAIN_NAMES[name]}
    stray = sorted(set(overrides) - set(gains) - set(_RUN_NAMES) - set(_ARM_NAMES))
    if stray:
        raise ParameterError(
            f"paper.run: override {stray[0]!r} does not apply to {name!r}; its parameters: "
            f"{', '.join(_GAIN_NAMES[name])}", owner="paper.run", name=stray[0])
    s = case_settings(case, **overrides)
    plant = arm(**{k: overrides[k] for k in _ARM_NAMES if k in overrides})
    ctrl = controller(name, dt=s["dt"], **gains)
    sigma = v.check_number("paper.run", "noise_sigma", s["noise_sigma"], lo=0.0)
    noise = MeasurementNoise(sigma, s["noise_variant"]) if sigma > 0 else None
    if sigma == 0:
        v.check_choice("paper.run", "noise_variant", s["noise_variant"], ("A", "B"))
    dist = SineDisturbance(s["disturbance_amplitude"], s["disturbance_frequency"],
                           s["disturbance_phase"])
    result = simulate(plant, ctrl, trajectory(case), duration=s["duration"], dt=s["dt"],
                      substeps=s["substeps"], disturbance=dist, noise=noise, seed=s["seed"],
                      velocity=s["velocity"])
    result.settings["case"] = case
    result.settings["noise_variant"] = s["noise_variant"] if noise is not None else None
    return result
