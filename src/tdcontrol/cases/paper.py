"""The paper's study: the 2-DOF arm, the controller parameters and the three cases of
section 4, exactly as ``docs/reproduction.md`` fixes what the paper leaves open.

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
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .. import _validate as v
from ..controllers import registry
from ..errors import ParameterError
from ..plants.two_link import TwoLinkArm
from ..signals import MeasurementNoise, SineDisturbance
from ..simulation import Result, RunInfo, simulate
from ..simulation.closed_loop import DELAY_NAMES
from ..trajectories import PiecewiseLinear, QuinticViaPoints
from .settings import PaperSettings

__all__ = [
    "CASES",
    "CONTROLLERS",
    "controller_names",
    "override_names",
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
    "PaperSettings",
    "run",
    "build_run",
    "split_overrides",
    "CaseRun",
    "monte_carlo",
    "monte_carlo_draws",
    "OVERRIDES",
    "CONTROLLER_PARAMETERS",
    "ROLES",
]

CASES = (1, 2, 3)
CONTROLLERS = registry.NAMES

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
#: What each controller stands for in the study's tables.
ROLES = {"antsm": "proposed (paper, eq. 39)", "cntsm": "paper's Controller 2 (eq. 37)",
         "ntsm": "paper's Controller 3 (eq. 38)", "tdc": "classical TDC (eq. 6), extra",
         "computed-torque": "model-based reference with an exact model, extra"}

#: The parameters each controller of the study takes, by name (``tdcontrol run --set``,
#: overrides of :func:`run`), read off the controller classes by the registry.
CONTROLLER_PARAMETERS = {name: registry.parameters(name) for name in CONTROLLERS}
# The loop delays [samples] (simulation.closed_loop.DELAY_NAMES) are passed on only when
# given: the cases have none.
_RUN_NAMES = ("dt", "duration", "substeps", "noise_variant", "noise_sigma", "seed", "velocity",
              "disturbance_amplitude", "disturbance_frequency", "disturbance_phase",
              *DELAY_NAMES)
_ARM_NAMES = ("l1", "l2", "m1", "m2", "g", "Fv", "Fc", "payload", "payload_time")
#: Every override :func:`run` accepts (of the built-in controllers, the comparison baselines'
#: included; :func:`override_names` also knows the ones registered later).
OVERRIDES = tuple(sorted(set().union(
    *CONTROLLER_PARAMETERS.values(),
    *(registry.parameters(c) for c in registry.names(comparison=True)), _RUN_NAMES, _ARM_NAMES)))


def controller_names() -> tuple[str, ...]:
    """Every registered controller, the comparison baselines and the user's own
    (``controllers.register``) included."""
    return registry.names(comparison=None)


def _parameters(name: str) -> tuple[str, ...]:
    return CONTROLLER_PARAMETERS.get(name) or registry.parameters(name)


def override_names() -> tuple[str, ...]:
    """Every override :func:`run` accepts now: :data:`OVERRIDES` and the parameters of any
    controller registered since."""
    extra = set().union(*(registry.parameters(c) for c in controller_names()
                          if c not in CONTROLLER_PARAMETERS))
    return OVERRIDES if not extra else tuple(sorted(set(OVERRIDES) | extra))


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

    A model-based controller (``computed-torque``, ``pd-gravity``, ``pd-ndob``) is handed
    ``model`` (default: the paper's arm, an exact model).
    """
    name = v.check_choice("paper.controller", "name", name, controller_names())
    v.check_no_unknown(f"paper.controller({name!r})", gains, _parameters(name))
    if registry.is_model_based(name):
        return registry.build(name, model=arm() if model is None else model, dt=dt, **gains)
    if name == "tdc":  # classical TDC's gains are not the paper's: only the TDE's are
        base = {"M_bar": PAPER_GAINS["M_bar"], "L": PAPER_GAINS["L"]}
    else:
        base = {key: PAPER_GAINS[key] for key in _parameters(name) if key in PAPER_GAINS}
    return registry.build(name, 2, dt=dt, **{**base, **gains})


def _check_case(case) -> int:
    if isinstance(case, bool) or not isinstance(case, int | np.integer) or case not in CASES:
        raise ParameterError(f"paper.case must be one of 1, 2, 3, got {v.fmt(case)}",
                             owner="paper", name="case", value=case)
    return int(case)


def case_settings(case: int, **overrides) -> PaperSettings:
    """The run settings of ``case`` after ``overrides`` (the part of :func:`run` that is not
    the controller): duration, dt, substeps, noise, seed, disturbance, as a frozen
    :class:`~tdcontrol.cases.settings.PaperSettings` (also a read-only mapping). Overrides that
    are not run settings (gains, arm parameters) are ignored here."""
    case = _check_case(case)
    noise = math.sqrt(NOISE_POWER / NOISE_SAMPLE_TIME) if case == 2 else 0.0
    given = {k: overrides[k] for k in _RUN_NAMES if k in overrides}
    return PaperSettings(**{"duration": _DURATION[case], "noise_sigma": noise, **given})


@dataclass(frozen=True, eq=False)
class CaseRun:
    """One run of a paper case, built but not simulated: what :func:`run` simulates and what
    the runner of the studies batches (:func:`tdcontrol.studies.run_chunk`).

    Attributes:
        case: 1, 2 or 3. controller_name: its registry name.
        plant: the arm. controller: the controller. trajectory: the case's reference.
        disturbance: ``tau_d`` of eq. (1) [N m]. noise: the measurement noise, or None.
        settings: :func:`case_settings` after the overrides (duration, dt, substeps, seed...),
            a :class:`~tdcontrol.cases.settings.PaperSettings`.
        arm_overrides: the overrides that went to the arm (``m2``...).
    """

    case: int
    controller_name: str
    plant: TwoLinkArm
    controller: object
    trajectory: object
    disturbance: SineDisturbance
    noise: MeasurementNoise | None
    settings: PaperSettings
    arm_overrides: dict

    @property
    def info(self) -> RunInfo:
        """The :class:`~tdcontrol.simulation.RunInfo` its result carries."""
        variant = self.settings.noise_variant if self.noise is not None else None
        return RunInfo(case=self.case, noise_variant=variant)

    @property
    def delays(self) -> dict:
        """The loop delays [samples] among the settings, as keyword arguments of
        :func:`tdcontrol.simulate` (empty when none was given)."""
        return self.settings.delays

    def simulate(self, effects=None) -> Result:
        """Simulate the run (:func:`tdcontrol.simulate`), with the plant ``effects``
        (:class:`~tdcontrol.PlantEffects`) if given."""
        s = self.settings
        return simulate(self.plant, self.controller, self.trajectory, duration=s.duration,
                        dt=s.dt, substeps=s.substeps, disturbance=self.disturbance,
                        noise=self.noise, seed=s.seed, velocity=s.velocity,
                        info=self.info, effects=effects, **self.delays)


def split_overrides(owner: str, name: str, overrides: Mapping) -> tuple[dict, dict]:
    """Check ``overrides`` of controller ``name`` and split off its gains: ``(gains, arm)``
    (the run settings are read by :func:`case_settings`).

    Raises:
        ParameterError: an unknown override, or a gain that ``name`` does not have.
    """
    v.check_no_unknown(owner, overrides, override_names(), what="override")
    gains = {k: val for k, val in overrides.items() if k in _parameters(name)}
    stray = sorted(set(overrides) - set(gains) - set(_RUN_NAMES) - set(_ARM_NAMES))
    if stray:
        raise ParameterError(
            f"{owner}: override {stray[0]!r} does not apply to {name!r}; its parameters: "
            f"{', '.join(_parameters(name))}", owner=owner, name=stray[0])
    return gains, {k: overrides[k] for k in _ARM_NAMES if k in overrides}


def build_run(case: int, controller_name: str, *, owner: str = "paper.run",
              **overrides) -> CaseRun:
    """The one override builder of the paper's cases: ``case`` with ``controller_name`` and
    ``overrides`` (as for :func:`run`) turned into the objects a simulation needs.

    Raises:
        ParameterError: unknown case, controller or override, or a value out of range; errors
            name ``owner``.
    """
    case = _check_case(case)
    name = v.check_choice(owner, "controller", controller_name, controller_names())
    gains, arm_overrides = split_overrides(owner, name, overrides)
    s = case_settings(case, **overrides)
    plant = arm(**arm_overrides)
    ctrl = controller(name, dt=s.dt, **gains)
    sigma = v.check_number(owner, "noise_sigma", s.noise_sigma, lo=0.0)
    noise = MeasurementNoise(sigma, s.noise_variant) if sigma > 0 else None
    if sigma == 0:
        v.check_choice(owner, "noise_variant", s.noise_variant, ("A", "B"))
    dist = SineDisturbance(s.disturbance_amplitude, s.disturbance_frequency,
                           s.disturbance_phase)
    return CaseRun(case=case, controller_name=name, plant=plant, controller=ctrl,
                   trajectory=trajectory(case), disturbance=dist, noise=noise, settings=s,
                   arm_overrides=arm_overrides)


def run(case: int, controller_name: str, *, effects=None, **overrides) -> Result:
    """Simulate one controller on one case of the paper.

    Args:
        case: 1 (smooth quintic), 2 (case 1 with measurement noise), 3 (triangle wave).
        controller_name: ``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"``,
            ``"computed-torque"``, or a comparison baseline (``"pid"``, ``"pd-gravity"``,
            ``"pd-ndob"``, ``"tde-sta"``; docs/baselines.md).
        **overrides: any controller parameter by its paper name (``k, a, rho1, rho2, beta, eta,
            Delta, K_min, K_max, phi, M_bar, L``; ``kp, kd``), any arm parameter (``m2``...),
            and ``dt, duration, substeps, noise_variant ("A"/"B"), noise_sigma [rad], seed,
            velocity, disturbance_amplitude [N m], disturbance_frequency [Hz],
            disturbance_phase [rad], measurement_delay, actuation_delay [samples]``.
        effects: plant effects (:class:`~tdcontrol.PlantEffects`, docs/plant-effects.md) on
            the arm, or None (the paper's ideal drive train).

    Raises:
        ParameterError: unknown case, controller or override (the valid ones are listed).
    """
    return build_run(case, controller_name, **overrides).simulate(effects)


def monte_carlo_draws(n_runs: int, seed: int, *, amplitude, phase, payload_spread: float,
                      m2: float) -> tuple[np.ndarray, np.ndarray]:
    """The one Monte Carlo draw stream of the project (:func:`monte_carlo` and the sweeps).

    Run ``r`` draws from its own generator ``default_rng(SeedSequence(seed).spawn(n_runs)[r])``
    (its values do not depend on ``n_runs`` nor on threads), always in this order: the
    disturbance amplitude, uniform in ``amplitude`` [N m]; its phase, uniform in ``phase``
    [rad]; ``m2 (1 + u)``, ``u`` uniform in ``[-payload_spread, payload_spread]`` [kg]; and the
    seed of its noise generator.

    Returns:
        ``(draws, seeds)``: shape (n_runs, 3) (amplitude, phase, m2) and (n_runs,) int64.
    """
    draws = np.empty((n_runs, 3))
    seeds = np.empty(n_runs, dtype=np.int64)
    for r, child in enumerate(np.random.SeedSequence(seed).spawn(n_runs)):
        rng = np.random.default_rng(child)
        draws[r, 0] = rng.uniform(amplitude[0], amplitude[1])
        draws[r, 1] = rng.uniform(phase[0], phase[1])
        draws[r, 2] = m2 * (1.0 + rng.uniform(-payload_spread, payload_spread))
        seeds[r] = rng.integers(2**63 - 1)
    return draws, seeds


def monte_carlo(case: int, controller_name: str, n_runs: int, *, seed: int = 0,
                amplitude=(0.5, 1.5), phase=(0.0, 2.0 * math.pi), payload_spread: float = 0.2,
                windows=None, series=None, threads: int | None = None, lanes=None,
                **overrides):
    """Monte Carlo study of one controller on one case: ``n_runs`` runs in parallel, each with
    its own disturbance, payload and noise.

    Run ``r`` draws, from its own generator ``default_rng(SeedSequence(seed).spawn(n_runs)[r])``
    and in this order: the disturbance amplitude, uniform in ``amplitude`` [N m]; its phase,
    uniform in ``phase`` [rad]; the tip mass ``m2 = m2_nominal (1 + u)``, ``u`` uniform in
    ``[-payload_spread, payload_spread]``; and the seed of its noise generator. The same
    ``seed`` gives the same numbers, bit for bit, whatever the number of threads, and run ``r``
    is the serial ``run(case, controller_name, disturbance_amplitude=..., disturbance_phase=...,
    m2=..., seed=..., **overrides)`` with its drawn values.

    Args:
        case, controller_name: as for :func:`run`.
        n_runs: number of runs, >= 1.
        seed: base seed, >= 0.
        amplitude: ``(low, high)`` of the disturbance amplitude [N m], 0 <= low <= high
            (the paper: 1 N m).
        phase: ``(low, high)`` of the disturbance phase [rad] (the paper: 0).
        payload_spread: relative half-width of the ``m2`` draw, in [0, 1).
        windows: RMSE windows (as :func:`tdcontrol.metrics.summary`); default the paper's
            zoom windows of the case, :data:`WINDOWS`, those that start within the run.
        series, threads, lanes: as for :func:`tdcontrol.simulate_batch`.
        **overrides: as for :func:`run`, except the drawn ``disturbance_amplitude`` and
            ``disturbance_phase`` (``seed`` is the base seed); ``m2`` sets the nominal tip
            mass.

    Returns:
        A :class:`tdcontrol.simulation.BatchResult`: ``result.rmse`` (also ``result["rmse"]``) has
        shape (n_runs, 2), the other metrics beside it, and the drawn values as the columns
        ``disturbance_amplitude``, ``disturbance_phase``, ``m2`` and ``seed`` (the noise seed).
    """
    from dataclasses import replace

    from ..simulation.batch import simulate_batch

    own = "paper.monte_carlo"
    case = _check_case(case)
    name = v.check_choice(own, "controller", controller_name, controller_names())
    n_runs = v.check_int(own, "n_runs", n_runs, lo=1)
    seed = v.check_int(own, "seed", seed, lo=0)
    amp = v.check_array(own, "amplitude", amplitude, (2,))
    if not 0.0 <= amp[0] <= amp[1]:
        raise ParameterError(f"{own}.amplitude must be (low, high) with 0 <= low <= high, got "
                             f"{v.fmt(amp)}", owner=own, name="amplitude", value=amplitude)
    ph = v.check_array(own, "phase", phase, (2,))
    if not ph[0] <= ph[1]:
        raise ParameterError(f"{own}.phase must be (low, high) with low <= high, got "
                             f"{v.fmt(ph)}", owner=own, name="phase", value=phase)
    spread = v.check_number(own, "payload_spread", payload_spread, lo=0.0, hi=1.0, hi_open=True)
    for key in ("disturbance_amplitude", "disturbance_phase"):
        if key in overrides:
            raise ParameterError(
                f"{own}: {key!r} is drawn per run; set its range with amplitude= or phase=",
                owner=own, name=key, value=overrides[key])
    base = build_run(case, name, owner=own, **overrides)
    s = base.settings
    arm_over = dict(base.arm_overrides)
    m2 = v.check_number(own, "m2", arm_over.pop("m2", ARM_PARAMS["m2"]), lo=0.0, lo_open=True)
    ctrl, noise = base.controller, base.noise
    draws, seeds = monte_carlo_draws(n_runs, seed, amplitude=amp, phase=ph,
                                     payload_spread=spread, m2=m2)
    plants = [arm(**arm_over, m2=float(draws[r, 2])) for r in range(n_runs)]
    dists = [SineDisturbance(float(draws[r, 0]), s.disturbance_frequency, float(draws[r, 1]))
             for r in range(n_runs)]
    result = simulate_batch(plants, ctrl, base.trajectory, duration=s.duration, dt=s.dt,
                            substeps=s.substeps, disturbance=dists, noise=noise,
                            seed=seeds.tolist(), velocity=s.velocity,
                            windows=[w for w in WINDOWS[case] if w[0] <= s.duration]
                            if windows is None else windows,
                            series=series, threads=threads, lanes=lanes, **base.delays)
    params = {"disturbance_amplitude": draws[:, 0].copy(), "disturbance_phase": draws[:, 1].copy(),
              "m2": draws[:, 2].copy(), "seed": seeds}
    for arr in params.values():
        arr.setflags(write=False)
    settings = {**result.settings, "case": case, "monte_carlo": {
        "seed": seed, "n_runs": n_runs, "amplitude": amp.tolist(), "phase": ph.tolist(),
        "payload_spread": spread, "m2_nominal": m2,
        "overrides": {k: np.asarray(val).tolist() if isinstance(val, np.ndarray) else val
                      for k, val in overrides.items() if k != "m2"}}}
    return replace(result, params=params, settings=settings)
