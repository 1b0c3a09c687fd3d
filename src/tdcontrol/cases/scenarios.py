"""Robot scenarios: the TDC family and a computed-torque baseline on MuJoCo arms.

>>> from tdcontrol.cases import scenarios
>>> result = scenarios.run_scenario("panda-payload", "antsm")
>>> results = scenarios.scenario_study("ur5-tracking", duration=2.0)

(``tdcontrol.studies.documents.scenario_document(results, "ur5-tracking")`` makes their
``metrics.json``.)

Scenarios (:data:`SCENARIO_SPECS`; the robot study runs :data:`SCENARIOS`):

* ``panda-payload``: the Franka Emika Panda (fingers locked) follows quintic segments through
  four configurations around its usual home pose (via points every 2.5 s, back home at 10 s),
  well inside the joint limits and away from the elbow and wrist singularities
  (``q4`` in [-2.4, -1.6] rad, ``q6`` in [1.5, 2.1] rad). At t = 5 s, while it rests at the
  third via point, it picks up a 2 kg point mass at the flange (``panda_link8``). Metric
  windows ``"before payload"`` (1 s to 5 s: the first second is the TDE start-up) and
  ``"after payload"`` (5 s to the end).
* ``ur5-tracking``: the Universal Robots UR5 on the same kind of path around its home pose
  (elbow ``q3`` in [1.2, 2.1] rad, wrist ``q5`` in [-1.9, -1.2] rad), no payload, with
  position-measurement noise of variant A (added to the position that forms ``e``, derivatives
  from the clean signal) and ``sigma = 1e-4 rad``. That is the order of the quantisation step of
  a 16-bit-per-turn joint encoder (``2 pi / 2**16 = 9.6e-5 rad``), conservative for the
  absolute encoders of such arms; the paper's ``3.2e-3 rad`` (0.18 deg) is thirty times
  coarser.

* ``iiwa-tracking``: the KUKA LBR iiwa 14 on such a path around its home pose (elbow ``q4`` in
  [-1.9, -1.2] rad, wrist ``q6`` in [0.6, 1.3] rad), with the UR5's measurement noise. It is
  not part of the robot study (:data:`SCENARIOS`); it gives every arm of the catalogue
  (:func:`tdcontrol.plants.robots.available`) a scenario for ``tdcontrol run --robot``.

All run at 1 kHz, the engine at 10 substeps (0.1 ms, RK4), for 10 s.

**Plant.** Friction and disturbance are not in the robot descriptions (the Panda's URDF has
0.003 N m s/rad of damping, the UR5's none), so the scenarios add them, scaled to each
joint's torque limit ``tau_lim`` (a wrist drive is weaker than a shoulder drive and so are its
friction and the loads it meets): viscous ``Fv = 0.01 tau_lim`` [N m s/rad] and Coulomb
``Fc = 0.01 tau_lim`` [N m] on top of the model's, and the paper's disturbance shape
``tau_d = A sin(pi t)`` with ``A = 0.01 tau_lim`` [N m] (Panda: 0.87 N m on joints 1-4,
0.12 N m on joints 5-7; UR5: 1.5 and 0.28 N m). These are assumptions of the project, not
identified values; ``Fv``, ``Fc`` and ``disturbance_amplitude`` override them.

**Torque limits.** The plant clips to the description's limits (Panda 87 / 12 N m, UR5 150 /
28 N m) and every controller gets ``tau_max`` equal to them, so its TDE sees the torque that
is actually applied. :func:`tdcontrol.metrics.saturation_fraction` reports how often the
command hit a limit.

**M_bar.** :func:`~tdcontrol.analysis.suggest_M_bar` with ``criterion="norm"`` on the nominal
model (no payload, masses scaled by ``mass_scale``), sampled inside the box the via points span
plus ``bounds_margin = 0.2 rad`` (clipped to the joint limits): the best diagonal in the 2-norm
with every sampled-loop pole above -1/2. The condition ``max_q ||I - M(q)^-1 M_bar||_2`` of the
chosen ``M_bar`` on the true plant, without and with the payload, is recorded in
``result.info.tde``.

**Gains.** The sliding-mode gains keep the paper's dimensionless structure (section 4.2:
``k = 1, a = 1.2, rho1 = rho2 = 2, beta = 0.5, eta = 20, Delta = 0.002, K_min = 2,
K_max = 10, phi = 0.05``) and rescale it to the robot with an error scale ``eps`` and a time
scale ``T_s`` relative to the paper's study. Writing ``e = eps e'`` and ``t = T_s t'`` makes the
closed loop of eq. (15) identical to the paper's in the primed variables when

.. math::
    k = k_p\\,\\varepsilon^{1-a} T_s^{a},\\quad \\rho_1 = \\rho_{1p}/T_s^2,\\quad
    \\rho_2, K_{min}, K_{max} = (\\cdot)_p\\,\\varepsilon/T_s^2,\\quad
    \\eta = \\eta_p\\,\\varepsilon/T_s^3,\\quad \\varphi, \\Delta = (\\cdot)_p\\,\\varepsilon,

with ``a`` and ``beta`` unchanged. Both arms use ``eps = 1`` and ``T_s = 0.5``:

* ``eps = 1``: with the paper's own gains the arms already track at the paper's error scale
  (a few hundredths of a degree), so the boundary layer ``phi = 0.05 rad`` and the dead zone
  ``Delta = 2e-3 rad`` stay; a smaller ``eps`` lowers the level at which the robust terms
  saturate and, on the Panda, made every sliding-mode controller worse (``eps = 0.3``: about
  three times the RMSE).
* ``T_s = 0.5`` doubles the paper's bandwidth (about 20 rad/s). It is bounded by the TDE: a
  diagonal ``M_bar`` that meets the condition only with a margin of 1 % lets the arm's
  acceleration follow the commanded one with a lag of tens of milliseconds in its worst
  direction, and an outer loop must stay slower than that lag. On the Panda classical TDC
  starts to oscillate after the payload at ``T_s = 0.35`` (28 rad/s) and saturates at
  ``T_s = 0.25``; on the UR5 the switching gain ``K_max ~ 1 / T_s^2`` turns the encoder noise
  into torques that sit at their limits 12 % of the time at ``T_s = 0.25``. ``T_s = 0.5``
  stays a factor of 1.4 below the first onset and 2 below saturation (``rho1 = rho2 = 8,
  K_min = 8, K_max = 40, eta = 160, k = 0.435``).

Classical TDC and computed torque share the outer-loop poles ``-omega`` (double) with
``omega = 10 / T_s = 20`` rad/s: ``kp = omega^2 = 400 s^-2``, ``kd = 2 omega = 40 s^-1``.

**Computed torque** gets ``plant.nominal(mass_scale, friction_scale)``: the exact arm without
the payload by default; ``mass_scale=0.9`` or ``friction_scale=0.5``, say, add model error.
It knows neither the disturbance nor, after 5 s, the payload.

Every value above is an override of :func:`run_scenario` (:data:`OVERRIDES`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .. import _validate as v
from .._memo import RecentResults
from ..controllers import registry
from ..controllers.gains import PAPER_DT, scale_gains
from ..errors import ParameterError
from ..plants import robots
from ..signals import MeasurementNoise, SineDisturbance
from ..simulation import Result, RunInfo, simulate
from ..simulation.closed_loop import DELAY_NAMES
from ..trajectories import QuinticViaPoints
from .paper import CONTROLLER_PARAMETERS, PAPER_GAINS
from .settings import ScenarioSettings

__all__ = [
    "SCENARIOS",
    "SCENARIO_SPECS",
    "CONTROLLERS",
    "RUNNABLE",
    "ROLES",
    "OVERRIDES",
    "WINDOW_NAMES",
    "ScenarioSpec",
    "TaskScenarioSpec",
    "TASK_SCENARIOS",
    "register_task_scenario",
    "available",
    "info",
    "scenario_name",
    "check_overrides",
    "scenario_settings",
    "ScenarioSettings",
    "scenario_gains",
    "scenario_windows",
    "scenario_bounds",
    "scenario_M_bar",
    "unit_inertia_scale",
    "trajectory",
    "run_scenario",
    "scenario_study",
]

_PI = math.pi

#: Controllers every scenario runs, in table order (as the paper study).
CONTROLLERS = registry.NAMES
#: What run_scenario runs by name: :data:`CONTROLLERS` and the comparison baselines
#: (docs/baselines.md), which the scenario studies leave out.
RUNNABLE = (*CONTROLLERS, *registry.names(comparison=True))
# The comparison baselines' gains stated for a joint of unit inertia (docs/baselines.md), and
# the per-joint inertia [kg m^2] a scenario multiplies them by: for the PD gains the nominal
# model's diagonal ``M_ii`` at the start of the reference (independent-joint design: the poles
# at the scenario's bandwidth on each joint's own inertia); for the observer's ``X^-1`` the
# scenario's ``M_bar``, whose TDE condition ``||I - M^-1 M_bar|| < 1`` on the box keeps the
# eigenvalues of ``L = X^-1 M^-1`` within ``(0, 2 omega_o)`` and so the sampled observer (the
# same first-order loop as the TDE) stable (with ``M_ii`` it diverges on the Panda, whose
# ``M^-1 diag(M)`` reaches 56 along the payload scenario).
_PER_INERTIA = {"pid": (("Kp", "Ki", "Kd"), "start"), "pd-gravity": (("Kp", "Kd"), "start"),
               "pd-ndob": (("X_inv",), "M_bar")}
#: What each controller stands for in the tables.
ROLES = {"antsm": "proposed (paper, eq. 39)", "cntsm": "paper's Controller 2 (eq. 37)",
         "ntsm": "paper's Controller 3 (eq. 38)", "tdc": "classical TDC (eq. 6)",
         "computed-torque": "model-based: nominal model without the payload"}
#: Labels of the metric windows of a scenario with a payload.
WINDOW_NAMES = ("before payload", "after payload")
#: The start-up of the TDE that the "before payload" window leaves out [s]
#: (docs/reproduction.md, item 5).
STARTUP = 1.0
#: The outer-loop natural frequency of classical TDC and computed torque at ``T_s = 1``
#: [rad/s] (the TDC defaults).
OMEGA = 10.0


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario's fixed description; everything else comes from the overrides.

    Attributes:
        name: the scenario's name (``"panda-payload"``).
        robot: the :func:`tdcontrol.robots.load` name.
        kind: the scenario kind on the command line (``"payload"``, ``"tracking"``).
        title: a one-line description.
        times: via-point times [s], shape (m,).
        points: via-point configurations [rad], shape (m, n), inside the joint limits.
        payload_mass: mass picked up at the flange [kg] (0: none).
        payload_time: when [s].
        noise_sigma: position-measurement noise [rad] (0: none).
        error_scale: ``eps`` of the gain rule (module docstring).
        time_scale: ``T_s`` of the gain rule.
    """

    name: str
    robot: str
    kind: str
    title: str
    times: tuple
    points: tuple
    payload_mass: float = 0.0
    payload_time: float = 5.0
    noise_sigma: float = 0.0
    error_scale: float = 1.0
    time_scale: float = 1.0

    @property
    def duration(self) -> float:
        """The scenario's length [s]: the last via point."""
        return float(self.times[-1])


_PANDA_HOME = (0.0, -_PI / 4, 0.0, -3 * _PI / 4, 0.0, _PI / 2, _PI / 4)
_UR5_HOME = (0.0, -_PI / 2, _PI / 2, -_PI / 2, -_PI / 2, 0.0)
_IIWA_HOME = (0.0, _PI / 6, 0.0, -_PI / 2, 0.0, _PI / 3, 0.0)

#: The scenarios by name.
SCENARIO_SPECS = {
    "panda-payload": ScenarioSpec(
        name="panda-payload", robot="panda", kind="payload",
        title="Franka Emika Panda picks up a 2 kg payload at t = 5 s",
        times=(0.0, 2.5, 5.0, 7.5, 10.0),
        points=(_PANDA_HOME,
                (0.5, -0.4, 0.3, -2.0, 0.4, 1.9, 1.2),
                (-0.3, -0.1, -0.3, -1.6, -0.4, 1.5, 0.3),
                (-0.6, -0.6, 0.4, -2.4, 0.3, 2.1, 0.9),
                _PANDA_HOME),
        payload_mass=2.0, payload_time=5.0, error_scale=1.0, time_scale=0.5),
    "ur5-tracking": ScenarioSpec(
        name="ur5-tracking", robot="ur5", kind="tracking",
        title="Universal Robots UR5 tracking with encoder-scale measurement noise",
        times=(0.0, 2.5, 5.0, 7.5, 10.0),
        points=(_UR5_HOME,
                (0.6, -1.2, 1.2, -1.6, -1.2, 0.5),
                (-0.4, -1.9, 1.9, -1.2, -1.9, -0.4),
                (0.3, -1.3, 2.1, -2.0, -1.4, 0.8),
                _UR5_HOME),
        payload_mass=0.0, noise_sigma=1e-4, error_scale=1.0, time_scale=0.5),
    "iiwa-tracking": ScenarioSpec(
        name="iiwa-tracking", robot="iiwa", kind="tracking",
        title="KUKA LBR iiwa 14 tracking with encoder-scale measurement noise",
        times=(0.0, 2.5, 5.0, 7.5, 10.0),
        points=(_IIWA_HOME,
                (0.5, 0.8, 0.4, -1.2, 0.5, 0.6, 0.6),
                (-0.4, 0.2, -0.3, -1.9, -0.4, 1.3, -0.5),
                (0.3, 0.7, 0.5, -1.4, 0.3, 0.9, 0.8),
                _IIWA_HOME),
        payload_mass=0.0, noise_sigma=1e-4, error_scale=1.0, time_scale=0.5),
}
#: The scenarios of the robot study (``reproduce --robots``); ``iiwa-tracking`` is there
#: so that every arm of the catalogue has a scenario (``tdcontrol run --robot iiwa``).
SCENARIOS = ("panda-payload", "ur5-tracking")

#: Friction and disturbance amplitude as fractions of each joint's torque limit.
FRICTION_FRACTION = 0.01
DISTURBANCE_FRACTION = 0.01
#: Margin [rad] around the via points' box where M_bar is chosen.
BOUNDS_MARGIN = 0.2

# The loop delays [samples] are passed to simulate only when given (the scenarios have none).
_RUN_NAMES = ("duration", "dt", "substeps", "seed", "velocity", "noise_sigma", "noise_variant",
              "disturbance_amplitude", "disturbance_frequency", "disturbance_phase",
              *DELAY_NAMES)
_PLANT_NAMES = ("payload_mass", "payload_time", "payload_offset", "Fv", "Fc")
_MODEL_NAMES = ("mass_scale", "friction_scale")
_RULE_NAMES = ("error_scale", "time_scale", "bounds_margin")
_SHARED_NAMES = _RUN_NAMES + _PLANT_NAMES + _MODEL_NAMES + _RULE_NAMES


def _parameters(controller: str) -> tuple[str, ...]:
    """The parameters of ``controller`` (a comparison baseline's from the registry)."""
    return CONTROLLER_PARAMETERS.get(controller) or registry.parameters(controller)


#: Every override :func:`run_scenario` accepts.
OVERRIDES = tuple(sorted(set().union(*map(_parameters, RUNNABLE), _SHARED_NAMES)))


# ----------------------------------------------------------------------------------------------
# names


@dataclass(frozen=True)
class TaskScenarioSpec:
    """A scenario whose controllers track an end-effector path, defined and run by another
    module of the cases (:mod:`tdcontrol.cases.task_space` registers ``panda-circle``).

    Attributes:
        name, robot, kind, title: as for :class:`ScenarioSpec`.
        duration: its length [s].
        controllers: the controller names it runs, in table order.
        overrides: the override names its ``run`` accepts.
        run: ``run(controller, *, progress=None, **overrides) -> Result`` (``progress`` as
            for :func:`run_scenario`).
    """

    name: str
    robot: str
    kind: str
    title: str
    duration: float
    controllers: tuple
    overrides: tuple
    run: Callable


#: The task-space scenarios by name (:func:`register_task_scenario`).
TASK_SCENARIOS: dict = {}


def register_task_scenario(spec: TaskScenarioSpec) -> None:
    """Make a task-space scenario known to :func:`available`, :func:`info` and
    :func:`run_scenario` (the module defining it calls this once, at import)."""
    TASK_SCENARIOS[spec.name] = spec


def available() -> list[str]:
    """The scenario names (``"panda-payload"``, ``"ur5-tracking"``, ``"iiwa-tracking"``,
    ``"panda-circle"``)."""
    return list(SCENARIO_SPECS) + list(TASK_SCENARIOS)


def info(name: str) -> ScenarioSpec | TaskScenarioSpec:
    """The :class:`ScenarioSpec` (or :class:`TaskScenarioSpec`) of scenario ``name``.

    Raises:
        ParameterError: unknown name (the valid ones are listed).
    """
    name = v.check_choice("scenarios", "name", name, available())
    return TASK_SCENARIOS[name] if name in TASK_SCENARIOS else SCENARIO_SPECS[name]


def scenario_name(robot: str, kind: str) -> str:
    """The scenario of ``robot`` of the given ``kind``: ``("panda", "payload")`` ->
    ``"panda-payload"``.

    Raises:
        ParameterError: no scenario for that robot, or not of that kind (the valid ones are
            listed).
    """
    specs = [info(name) for name in available()]
    arms = tuple(dict.fromkeys(s.robot for s in specs))
    robot = v.check_choice("scenario_name", "robot", robot, arms)
    kinds = {s.kind: s.name for s in specs if s.robot == robot}
    kind = v.check_choice(f"scenario_name({robot!r})", "kind", kind, kinds)
    return kinds[kind]


def _check_controller(owner: str, controller) -> str:
    return v.check_choice(owner, "controller", controller, RUNNABLE)


def _check_overrides(owner: str, overrides: Mapping, controllers: Sequence[str]) -> None:
    """Unknown names, and gains that none of ``controllers`` has, are errors."""
    v.check_no_unknown(owner, overrides, OVERRIDES, what="override")
    accepted = set(_SHARED_NAMES).union(*(_parameters(c) for c in controllers))
    stray = sorted(set(overrides) - accepted)
    if stray:
        names = sorted(set().union(*(_parameters(c) for c in controllers)))
        which = ", ".join(repr(c) for c in controllers)
        whose = "its" if len(controllers) == 1 else "their"
        raise ParameterError(
            f"{owner}: override {stray[0]!r} does not apply to {which}; {whose} gains: "
            f"{', '.join(names)}", owner=owner, name=stray[0], value=overrides[stray[0]])


def check_overrides(name: str, controller: str, overrides: Mapping,
                    owner: str = "run_scenario") -> str:
    """Check that :func:`run_scenario` of scenario ``name`` takes ``controller`` and the names
    of ``overrides`` (their values are checked by the run); returns the controller's name.

    Raises:
        ParameterError: unknown scenario, controller or override, or an override that does
            not apply to the controller (the valid ones are listed).
    """
    spec = info(name)
    if isinstance(spec, TaskScenarioSpec):
        controller = v.check_choice(owner, "controller", controller, spec.controllers)
        v.check_no_unknown(owner, overrides, spec.overrides, what="override")
        return controller
    controller = _check_controller(owner, controller)
    _check_overrides(owner, overrides, (controller,))
    return controller


# ----------------------------------------------------------------------------------------------
# settings


def trajectory(name: str) -> QuinticViaPoints:
    """The reference of scenario ``name``: quintic segments through its via points [rad]."""
    spec = info(name)
    return QuinticViaPoints(np.array(spec.times), np.array(spec.points))


def _robot_limits(spec: ScenarioSpec):
    """The robot's torque limits [N m] and joint limits [rad] (loads the description)."""
    plant = robots.load(spec.robot)
    return plant.torque_limit, plant.joint_limits


def _as_list(x) -> float | list:
    arr = np.asarray(x, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.tolist()


def _per_joint(lo):
    return lambda owner, key, val, n: v.check_per_joint(owner, key, val, n, lo=lo).tolist()


def _noise_sigma(owner, key, val, n):
    if np.ndim(val) == 0:
        return v.check_number(owner, key, val, lo=0.0)
    return v.check_per_joint(owner, key, val, n, lo=0.0).tolist()


def _friction_scale(owner, key, val, n):
    out = _as_list(v.check_per_joint(owner, key, val, n, lo=0.0))
    return out[0] if np.ndim(out) and len(set(out)) == 1 else out


def _positive(owner, key, val, n):
    return v.check_number(owner, key, val, lo=0.0, lo_open=True)


def _nonnegative(owner, key, val, n):
    return v.check_number(owner, key, val, lo=0.0)


#: How each setting is checked, in the order the checks run (the first bad value is the error).
_CHECKS = {
    "dt": _positive,
    "substeps": lambda owner, key, val, n: v.check_int(owner, key, val, lo=1),
    "seed": lambda owner, key, val, n: v.check_int(owner, key, val, lo=0),
    "velocity": lambda owner, key, val, n: v.check_choice(owner, key, val,
                                                          ("difference", "measured")),
    "noise_sigma": _noise_sigma,
    "noise_variant": lambda owner, key, val, n: v.check_choice(owner, key, val, ("A", "B")),
    "disturbance_amplitude": _per_joint(None), "disturbance_frequency": _per_joint(0.0),
    "disturbance_phase": _per_joint(None), "Fv": _per_joint(0.0), "Fc": _per_joint(0.0),
    "payload_mass": _nonnegative, "payload_time": _nonnegative,
    "payload_offset": lambda owner, key, val, n: v.check_array(owner, key, val, (3,)).tolist(),
    "mass_scale": _positive, "friction_scale": _friction_scale,
    "error_scale": _positive, "time_scale": _positive, "bounds_margin": _nonnegative,
}


def _check_settings(owner: str, scenario: str, values: Mapping) -> dict:
    """:class:`ScenarioSettings`'s validation of ``values`` for ``scenario``."""
    return _settings(owner, info(scenario), values, None)


def _settings(owner: str, spec: ScenarioSpec, overrides: Mapping, torque_limit) -> dict:
    """The values of :class:`~tdcontrol.cases.settings.ScenarioSettings` after ``overrides``
    (validated, JSON-able, in the field order; the loop delays as given, when given)."""
    n = len(spec.points[0])
    lim = np.full(n, np.inf) if torque_limit is None else np.asarray(torque_limit)
    scaled = np.where(np.isfinite(lim), lim, 0.0)
    raw = {"duration": spec.duration, "dt": 1e-3, "substeps": 10, "seed": 0,
           "velocity": "difference", "noise_sigma": spec.noise_sigma, "noise_variant": "A",
           "disturbance_amplitude": DISTURBANCE_FRACTION * scaled,
           "disturbance_frequency": 0.5, "disturbance_phase": 0.0,
           "payload_mass": spec.payload_mass, "payload_time": spec.payload_time,
           "payload_offset": (0.0, 0.0, 0.0),
           "Fv": FRICTION_FRACTION * scaled, "Fc": FRICTION_FRACTION * scaled,
           "mass_scale": 1.0, "friction_scale": 1.0,
           "error_scale": spec.error_scale, "time_scale": spec.time_scale,
           "bounds_margin": BOUNDS_MARGIN}
    raw.update({k: overrides[k] for k in _SHARED_NAMES if k in overrides})
    checked = {"duration": v.check_number(owner, "duration", raw.pop("duration"), lo=0.0,
                                          hi=spec.duration, lo_open=True)}
    checked.update({key: check(owner, key, raw.pop(key), n) for key, check in _CHECKS.items()})
    # The field order of ScenarioSettings, then the delays (checked by the run).
    order = [f for f in ScenarioSettings.names() if f in checked]
    return {**{k: checked[k] for k in order}, **raw}


def scenario_settings(name: str, **overrides) -> ScenarioSettings:
    """The settings of scenario ``name`` that are not a controller's gains, after
    ``overrides``: run (duration, dt, substeps, seed, velocity, noise, disturbance), plant
    (payload, friction ``Fv``/``Fc``), nominal model (``mass_scale``, ``friction_scale``) and
    gain rule (``error_scale``, ``time_scale``, ``bounds_margin``), as a frozen
    :class:`~tdcontrol.cases.settings.ScenarioSettings` (per-joint values are tuples; its
    read-only mapping view and ``as_dict()`` give them as lists).

    Raises:
        ParameterError: unknown scenario or override, or a value out of range.
    """
    owner = "scenario_settings"
    spec = info(name)
    _check_overrides(owner, overrides, CONTROLLERS)
    shared = {k: val for k, val in overrides.items() if k in _SHARED_NAMES}
    return ScenarioSettings.from_values(spec.name,
                                        _settings(owner, spec, shared, _robot_limits(spec)[0]))


def scenario_gains(name: str, controller: str, **overrides) -> dict:
    """The gains of ``controller`` in scenario ``name`` by their paper names (module docstring:
    the paper's values rescaled by ``error_scale`` and ``time_scale``), any of them overridden.

    ``M_bar`` and ``tau_max`` are not included unless overridden: :func:`run_scenario` takes
    them from :func:`scenario_M_bar` and the plant's torque limits. A comparison baseline's
    torque and observer gains are given per unit inertia: :func:`run_scenario` multiplies those
    not overridden by each joint's inertia (docs/baselines.md).
    """
    owner = "scenario_gains"
    spec = info(name)
    controller = _check_controller(owner, controller)
    _check_overrides(owner, overrides, (controller,))
    eps = v.check_number(owner, "error_scale", overrides.get("error_scale", spec.error_scale),
                         lo=0.0, lo_open=True)
    ts = v.check_number(owner, "time_scale", overrides.get("time_scale", spec.time_scale),
                        lo=0.0, lo_open=True)
    return _gains(controller, eps, ts, overrides)


def _gains(controller: str, eps: float, ts: float, overrides: Mapping) -> dict:
    names = _parameters(controller)
    if controller not in CONTROLLER_PARAMETERS:
        # A comparison baseline: its own defaults at 1 ms, moved by the same rule.
        gains = scale_gains(registry.gains_for_dt(controller, PAPER_DT), time_scale=ts,
                            error_scale=eps)
        gains.update({k: val for k, val in overrides.items() if k in names})
        return gains
    p = PAPER_GAINS
    a = p["a"]
    base = {"k": p["k"] * eps ** (1.0 - a) * ts**a, "a": a, "rho1": p["rho1"] / ts**2,
            "rho2": p["rho2"] * eps / ts**2, "beta": p["beta"], "eta": p["eta"] * eps / ts**3,
            "Delta": p["Delta"] * eps, "K_min": p["K_min"] * eps / ts**2,
            "K_max": p["K_max"] * eps / ts**2, "phi": p["phi"] * eps,
            "kp": (OMEGA / ts) ** 2, "kd": 2.0 * OMEGA / ts}
    gains = {k: val for k, val in base.items() if k in names}
    gains.update({k: val for k, val in overrides.items() if k in names})
    return gains


def scenario_windows(name: str, **overrides) -> dict:
    """The metric windows ``{label: (t0, t1)}`` [s] of scenario ``name``.

    With a payload attached at ``t_p`` inside the run: ``"before payload"`` from
    ``min(STARTUP, t_p / 2)`` to ``t_p`` and ``"after payload"`` from ``t_p`` to the end; a
    window that would be empty is left out. Without a payload: none.
    """
    owner = "scenario_windows"
    spec = info(name)
    _check_overrides(owner, overrides, CONTROLLERS)
    s = _settings(owner, spec, {k: val for k, val in overrides.items() if k in _SHARED_NAMES},
                  None)
    return _windows(ScenarioSettings.from_values(spec.name, s))


def _windows(s: ScenarioSettings) -> dict:
    t_end, t_p = s.duration, s.payload_time
    if s.payload_mass <= 0.0 or t_p >= t_end:
        return {}
    out = {}
    start = min(STARTUP, 0.5 * t_p)
    if t_p > start:
        out[WINDOW_NAMES[0]] = (start, t_p)
    out[WINDOW_NAMES[1]] = (t_p, t_end)
    return out


def scenario_bounds(name: str, margin: float = BOUNDS_MARGIN) -> np.ndarray:
    """The box the via points of scenario ``name`` span, widened by ``margin`` [rad] and
    clipped to the joint limits: where ``M_bar`` is chosen. Shape (n, 2) [rad].

    Quintic segments between via points are monotone in every joint, so the reference stays in
    the via points' box.
    """
    spec = info(name)
    margin = v.check_number("scenario_bounds", "margin", margin, lo=0.0)
    return _bounds(spec, margin, _robot_limits(spec)[1])


def _bounds(spec: ScenarioSpec, margin: float, joint_limits) -> np.ndarray:
    pts = np.asarray(spec.points, dtype=float)
    lo = np.maximum(pts.min(axis=0) - margin, joint_limits[:, 0])
    hi = np.minimum(pts.max(axis=0) + margin, joint_limits[:, 1])
    return np.stack([lo, hi], axis=1)


class _MassAt:
    """The mass matrix of an engine plant at a fixed time: before or after the payload."""

    def __init__(self, plant, t: float):
        self._plant = plant
        self._t = t
        self.n = plant.n
        self.joint_limits = plant.joint_limits

    def mass_matrix(self, q):
        return self._plant.mass_matrix(q, self._t)


#: What :func:`_tde` found, by the scenario and the settings the plant, the nominal model and
#: the bounds are made of: the runs of a Monte Carlo sweep or a tuning study differ in their
#: seeds, draws and gains only, and on the Panda the condition's 3000 mass matrices took 0.14 s
#: of a 0.05 s run's 0.18 s. The 64 most recent, shared by threads.
_TDE = RecentResults(64)


def _tde(spec: ScenarioSpec, plant, nominal, s: ScenarioSettings, M_bar=None) -> dict:
    """``M_bar`` (suggested on the nominal model unless given) and its TDE condition on the
    true plant, without and with the payload: :func:`_find_tde`, remembered (a copy)."""
    if M_bar is not None:
        M_bar = v.check_mass_matrix("run_scenario", "M_bar", M_bar, plant.n)
    key = (spec.name, spec.robot, s.payload_mass, s.payload_time, s.payload_offset, s.Fv, s.Fc,
           s.mass_scale, s.friction_scale, s.bounds_margin,
           None if M_bar is None else (M_bar.shape, M_bar.tobytes()))
    found = _TDE.get(key)
    if found is not None:
        return copy.deepcopy(found)
    out = _find_tde(spec, plant, nominal, s, M_bar)
    _TDE.put(key, copy.deepcopy(out))
    return out


def _find_tde(spec: ScenarioSpec, plant, nominal, s: ScenarioSettings, M_bar) -> dict:
    """:func:`_tde` computed (``M_bar`` checked, or None)."""
    from ..analysis import suggest_M_bar, tde_condition

    bounds = _bounds(spec, s.bounds_margin, plant.joint_limits)
    out = {"bounds": bounds.tolist(), "bounds_margin": s.bounds_margin}
    if M_bar is None:
        # The 2-norm criterion (guarded against negative poles): at 1 kHz with the doubled
        # bandwidth of these scenarios it tracks the Panda several times better than the pole
        # criterion, whose choice measures 1.3 in the norm there.
        sug = suggest_M_bar(_MassAt(nominal, -np.inf), bounds=bounds, criterion="norm")
        M_bar = np.asarray(sug.M_bar)
        out.update(source="suggest_M_bar", suggestion_ok=sug.ok, suggestion_value=sug.value,
                   suggestion_target=sug.target, suggestion_best=sug.poles[1])
    else:
        out["source"] = "override"
        if np.array_equal(M_bar, np.diag(np.diag(M_bar))):
            M_bar = np.diag(M_bar)
    out["M_bar"] = M_bar.tolist()
    out["condition"] = float(tde_condition(_MassAt(plant, -np.inf), M_bar, bounds=bounds))
    if plant.payload_mass > 0.0:
        out["condition_with_payload"] = float(
            tde_condition(_MassAt(plant, np.inf), M_bar, bounds=bounds))
    else:
        out["condition_with_payload"] = None
    return out


def scenario_M_bar(name: str, **overrides) -> dict:
    """``M_bar`` of scenario ``name`` and its TDE condition.

    Returns:
        ``{"M_bar": [...] (diagonal, [kg m^2]), "source", "bounds" ((n, 2) [rad]),
        "condition" (``max_q ||I - M^-1 M_bar||_2`` on the plant without payload),
        "condition_with_payload" (None without payload), "suggestion_ok", ...}``.
    """
    owner = "scenario_M_bar"
    spec = info(name)
    _check_overrides(owner, overrides, CONTROLLERS)
    plant, nominal, s = _build(owner, spec, overrides)
    return _tde(spec, plant, nominal, s, overrides.get("M_bar"))


# ----------------------------------------------------------------------------------------------
# runs


def _build(owner: str, spec: ScenarioSpec, overrides: Mapping):
    """The true plant, the nominal model and the settings."""
    shared = {k: val for k, val in overrides.items() if k in _SHARED_NAMES}
    torque_limit, _ = _robot_limits(spec)
    s = ScenarioSettings.from_values(spec.name, _settings(owner, spec, shared, torque_limit))
    return (*_plant_and_model(s, spec.robot), s)


def _plant_and_model(s: ScenarioSettings, robot: str):
    """The true plant of ``robot`` with the settings' payload and friction, and its nominal
    model (``mass_scale``, ``friction_scale``)."""
    d = s.as_dict()  # the plant takes the per-joint values as lists, as it always has
    plant = robots.load(robot, damping=d["Fv"], frictionloss=d["Fc"],
                        payload_mass=s.payload_mass, payload_time=s.payload_time,
                        payload_offset=d["payload_offset"])
    nominal = plant.nominal(mass_scale=s.mass_scale, friction_scale=d["friction_scale"])
    return plant, nominal


def _make_controller(name: str, n: int, gains: Mapping, s: ScenarioSettings, M_bar, nominal,
                     limit):
    gains = dict(gains)
    if "tau_max" not in gains and limit is not None:
        gains["tau_max"] = np.asarray(limit)
    if registry.is_model_based(name):
        return registry.build(name, n, model=nominal, dt=s.dt, **gains)
    if registry.has_tde(name):  # PID has neither
        gains.setdefault("L", s.dt)
        gains.setdefault("M_bar", M_bar)
    return registry.build(name, n, dt=s.dt, **gains)


def _signals(s: ScenarioSettings):
    """The measurement noise (None without) and the disturbance of the settings."""
    d = s.as_dict()  # per-joint values as lists, as the signals always got them
    sigma = np.asarray(d["noise_sigma"], dtype=float)
    noise = MeasurementNoise(d["noise_sigma"], s.noise_variant) if np.any(sigma > 0) else None
    dist = SineDisturbance(d["disturbance_amplitude"], d["disturbance_frequency"],
                           d["disturbance_phase"])
    return noise, dist


def unit_inertia_scale(name: str, controller: str) -> dict:
    """The per-joint inertia [kg m^2] scenario ``name`` multiplies each of ``controller``'s
    gains by that the baseline states for a joint of unit inertia (docs/baselines.md):
    ``pid``'s and ``pd-gravity``'s PD gains by the nominal model's ``M_ii`` at the start of the
    reference, ``pd-ndob``'s ``X_inv`` by the scenario's ``M_bar``; empty for every other
    controller. Loads the robot (MuJoCo).

    Returns:
        ``{gain: array of shape (n,)}``: ``run_scenario(name, controller, gain=g * scale)``
        runs what ``g`` per unit inertia means on this arm.

    Raises:
        ParameterError: an unknown scenario (joint space) or controller.
        MissingDependency: MuJoCo or the robot's description is not installed.
    """
    own = "scenarios.unit_inertia_scale"
    name = v.check_choice(own, "name", name, tuple(SCENARIO_SPECS))
    controller = v.check_choice(own, "controller", controller, RUNNABLE)
    if controller not in _PER_INERTIA:
        return {}
    names, source = _PER_INERTIA[controller]
    spec = SCENARIO_SPECS[name]
    _plant, nominal, _settings = _build(own, spec, {})
    M_bar = np.asarray(scenario_M_bar(name)["M_bar"]) if source == "M_bar" else None
    unit = _per_inertia(spec, controller, dict.fromkeys(names, 1.0), {}, nominal, M_bar)
    return {k: np.asarray(unit[k], dtype=float) for k in names}


def _needs_M_bar(controller: str) -> bool:
    """Whether ``controller`` runs on the scenario's ``M_bar``: its TDE, or its gains."""
    return registry.has_tde(controller) or _PER_INERTIA.get(controller, ((), ""))[1] == "M_bar"


def _per_inertia(spec, name, gains, overrides, nominal, M_bar) -> dict:
    """``gains`` with those of ``_PER_INERTIA`` that were not overridden multiplied by their
    per-joint inertia [kg m^2]."""
    if name not in _PER_INERTIA:
        return gains
    scaled, source = _PER_INERTIA[name]
    if source == "M_bar":
        inertia = np.diag(M_bar) if M_bar.ndim == 2 else M_bar
    else:
        inertia = np.diag(nominal.mass_matrix(np.asarray(spec.points[0], dtype=float)))
    out = dict(gains)
    for key in scaled:
        if key not in overrides:
            out[key] = (np.asarray(gains[key], dtype=float) * inertia).tolist()
    return out


def _simulate(spec, name, plant, nominal, s: ScenarioSettings, overrides, tde,
              progress=None, effects=None) -> Result:
    gains = _gains(name, s.error_scale, s.time_scale, overrides)
    M_bar = None if tde is None else np.asarray(tde["M_bar"])
    gains = _per_inertia(spec, name, gains, overrides, nominal, M_bar)
    ctrl = _make_controller(name, plant.n, gains, s, M_bar, nominal, plant.torque_limit)
    noise, dist = _signals(s)
    limit = plant.torque_limit
    scenario = {
        "name": spec.name, "robot": spec.robot, "title": spec.title,
        **{k: val for k, val in s.as_dict().items()
           if k not in ("duration", "dt", "substeps", "seed", "velocity", *DELAY_NAMES)},
        "noise_variant": s.noise_variant if noise is not None else None,
        "torque_limit": None if limit is None else np.asarray(limit).tolist(),
        "windows": {k: list(w) for k, w in _windows(s).items()},
    }
    info = RunInfo(noise_variant=scenario["noise_variant"], scenario=scenario,
                   tde=tde if registry.has_tde(name) else None)
    return simulate(plant, ctrl, trajectory(spec.name), duration=s.duration, dt=s.dt,
                    substeps=s.substeps, disturbance=dist, noise=noise, seed=s.seed,
                    velocity=s.velocity, info=info, progress=progress, effects=effects,
                    **s.delays)


def run_scenario(name: str, controller: str = "antsm", *,
                 progress: Callable[[int, int], None] | None = None, effects=None,
                 **overrides) -> Result:
    """Simulate one controller on one scenario.

    Args:
        name: one of :data:`SCENARIOS`, or a task-space scenario (:data:`TASK_SCENARIOS`,
            run by its own module with its own controllers and overrides).
        controller: ``"antsm"``, ``"cntsm"``, ``"ntsm"``, ``"tdc"``, ``"computed-torque"``, or a
            comparison baseline (``"pid"``, ``"pd-gravity"``, ``"pd-ndob"``, ``"tde-sta"``:
            their defaults moved by the scenario's ``error_scale`` and ``time_scale``, the
            model-based ones handed the nominal model, as computed torque).
        **overrides: gains by their paper names (``k, a, rho1, rho2, beta, eta, Delta,
            K_min, K_max, K0, adaptive, phi, switching, M_bar, L, accel_cutoff, tau_max``;
            ``kp, kd, include_friction``), the run (``duration`` [s], ``dt`` [s], ``substeps``,
            ``seed``, ``velocity``, ``noise_sigma`` [rad], ``noise_variant`` ("A"/"B"),
            ``disturbance_amplitude`` [N m], ``disturbance_frequency`` [Hz],
            ``disturbance_phase`` [rad], ``measurement_delay``, ``actuation_delay``
            [samples]), the plant (``payload_mass`` [kg], ``payload_time``
            [s], ``payload_offset`` [m], ``Fv`` [N m s/rad], ``Fc`` [N m]), the nominal model
            (``mass_scale``, ``friction_scale``) and the gain rule (``error_scale``,
            ``time_scale``, ``bounds_margin`` [rad]). See :data:`OVERRIDES`.
        progress: ``progress(done, total)`` [samples] during the simulation (see
            :func:`tdcontrol.simulate`), or None.
        effects: plant effects (:class:`tdcontrol.PlantEffects`) for the run, or None; not
            for a task-space scenario.

    Returns:
        A :class:`~tdcontrol.simulation.Result`; ``info.scenario`` holds the scenario's
        settings and windows, ``info.tde`` the ``M_bar`` and its TDE condition.

    Raises:
        ParameterError: unknown scenario, controller or override (the valid ones are listed),
            an override that does not apply to the controller, or a value out of range.
        MissingDependency: MuJoCo or the robot descriptions are not installed.
    """
    owner = "run_scenario"
    spec = info(name)
    if isinstance(spec, TaskScenarioSpec):
        if effects is not None:
            raise ParameterError(f"{owner}.effects: the task-space scenario {name!r} takes no "
                                 "plant effects", owner=owner, name="effects", value=effects)
        return spec.run(controller, progress=progress, **overrides)
    controller = _check_controller(owner, controller)
    _check_overrides(owner, overrides, (controller,))
    plant, nominal, s = _build(owner, spec, overrides)
    tde = None
    if _needs_M_bar(controller):
        tde = _tde(spec, plant, nominal, s, overrides.get("M_bar"))
    return _simulate(spec, controller, plant, nominal, s, overrides, tde, progress, effects)


Progress = Callable[[str, int, int, str], None]


def scenario_study(name: str, controllers: Sequence[str] = CONTROLLERS, *,
                   progress: Progress | None = None, **overrides) -> dict[str, Result]:
    """Run scenario ``name`` with every controller of ``controllers``.

    ``M_bar`` is chosen once and shared by the TDC family. A gain override goes to the
    controllers that have that gain; one that none of them has is an error.

    Args:
        name: one of :data:`SCENARIOS`.
        controllers: names of :data:`CONTROLLERS`.
        progress: called as ``progress("simulate", done, total, controller)`` after each run.
        **overrides: as for :func:`run_scenario`.

    Returns:
        ``{controller: Result}`` in the order given.
    """
    owner = "scenario_study"
    spec = info(name)
    if isinstance(controllers, str):
        controllers = (controllers,)
    controllers = tuple(dict.fromkeys(_check_controller(owner, c) for c in controllers))
    if not controllers:
        raise ParameterError(f"{owner}.controllers must name at least one controller, got none",
                             owner=owner, name="controllers")
    _check_overrides(owner, overrides, controllers)
    plant, nominal, s = _build(owner, spec, overrides)
    tde = None
    if any(_needs_M_bar(c) for c in controllers):
        tde = _tde(spec, plant, nominal, s, overrides.get("M_bar"))
    out = {}
    for i, c in enumerate(controllers):
        own = {k: val for k, val in overrides.items()
               if k in _SHARED_NAMES or k in _parameters(c)}
        out[c] = _simulate(spec, c, plant, nominal, s, own, tde)
        if progress is not None:
            progress("simulate", i + 1, len(controllers), c)
    return out


ScenarioSettings._check = staticmethod(_check_settings)
