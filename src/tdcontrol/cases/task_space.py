"""Task-space cases: the paper's arm in Cartesian space, and the Panda tracing a circle.

>>> from tdcontrol.cases import task_space
>>> result = task_space.run_cartesian(1, "antsm")            # the two-link arm, case 1
>>> result = task_space.run_panda_circle("antsm")            # needs tdcontrol[robots]

**Two-link, Cartesian case 1** (:func:`run_cartesian`). The tip of the paper's arm follows the
image of the paper's joint trajectory under the forward kinematics
(:class:`~tdcontrol.cartesian.JointImage`), with the paper's arm, disturbance, sample rate,
integration and gains (section 4.2; the surface and reaching gains now act on metres). The
reference starts at ``q = 0``: the arm stretched out, a singular configuration, which the damped
least-squares inverse (``damping = 0.01 m``) passes; the first second is the start-up of the TDE
as in the joint-space case. The same controllers run in joint space on case 1 and their tip
error is measured on the same path (:func:`joint_space_cartesian`), so the three paper
controllers compare in both spaces.

**panda-circle** (:func:`run_panda_circle`). The Panda's flange (``panda_link8``) traces a
circle of 10 cm diameter (``radius = 0.05 m``) at 0.5 Hz in the vertical y-z plane through its
position at the home pose of ``panda-payload``, starting there at rest (the angular rate rises
over the first second, :class:`~tdcontrol.cartesian.Circle`), for 10 s; a 2 kg payload is
attached to the flange at t = 5 s. Friction, disturbance (``A = 0.01 tau_lim`` on
``sin(pi t)``), torque limits, ``M_bar`` and the gain rule (``eps = 1, T_s = 0.5``) are those of
``panda-payload`` (:mod:`tdcontrol.cases.scenarios`), so the two Panda scenarios differ only in the
reference and the space the law acts in. ``M_bar`` is the one ``panda-payload`` chooses over the
box of its via points, which contains the circle's inverse kinematics (a test checks it).
Controllers (:data:`PANDA_CIRCLE_CONTROLLERS`):

* ``tdc``, ``ntsm``, ``cntsm``, ``antsm``: the task-space forms
  (:mod:`tdcontrol.controllers.task_space`), nullspace posture task towards the home pose
  (``posture_kp = 25 s^-2``, ``posture_kd = 10 s^-1``), ``damping = 0.01 m``;
* ``antsm-joint``: the joint-space ANTSM tracking the circle through inverse kinematics computed
  once before the run (:func:`~tdcontrol.cartesian.joint_reference`);
* ``computed-torque``: operational-space computed torque on the nominal model without the
  payload (:class:`~tdcontrol.controllers.task_space.TaskSpaceComputedTorque`),
  ``kp = 400 s^-2``, ``kd = 40 s^-1`` as the joint-space baseline of ``panda-payload``.

Metric windows ``"before payload"`` (1 s to 5 s) and ``"after payload"`` (5 s to the end); the
figure of merit is the Cartesian position RMSE [mm] (:func:`tdcontrol.metrics.position_rmse`).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from .. import _validate as v
from ..cartesian import Circle, JointImage, joint_reference
from ..controllers import build
from ..controllers.registry import build_task_space, names, task_space_parameters
from ..errors import ParameterError
from ..metrics import position_rmse
from ..plants import robots
from ..signals import MeasurementNoise, SineDisturbance
from ..simulation import Result, RunInfo, simulate
from . import paper, scenarios
from .settings import ScenarioSettings

__all__ = ["CARTESIAN_CONTROLLERS", "PANDA_CIRCLE_CONTROLLERS", "JOINT_VARIANTS",
           "PANDA_CIRCLE", "cartesian_trajectory", "run_cartesian",
           "joint_space_cartesian", "with_end_effector", "panda_circle_trajectory",
           "run_panda_circle", "position_table", "PANDA_CIRCLE_OVERRIDES",
           "cartesian_overrides", "panda_circle_settings", "BASE_SCENARIO"]

#: Controllers of the two-link Cartesian case, in table order: the registry's model-free
#: task-space forms (``antsm, cntsm, ntsm, tdc``).
CARTESIAN_CONTROLLERS = names(space="task", model_free=True)
#: The joint-space runs of ``panda-circle`` through inverse kinematics, by name: the proposed
#: law's (``"antsm-joint"`` -> ``"antsm"``).
JOINT_VARIANTS = {f"{law}-joint": law for law in names(tag="proposed")}
#: Controllers of ``panda-circle``, in table order: the model-free task-space forms, the
#: joint-space variant, the model-based one (``antsm, cntsm, ntsm, tdc, antsm-joint,
#: computed-torque``).
PANDA_CIRCLE_CONTROLLERS = (*names(space="task", model_free=True), *JOINT_VARIANTS,
                            *names(space="task", model_free=False))
#: The fixed description of ``panda-circle``.
PANDA_CIRCLE = {"name": "panda-circle", "robot": "panda", "radius": 0.05, "frequency": 0.5,
                "ramp": 1.0, "duration": 10.0, "plane": ("y", "z"), "payload_mass": 2.0,
                "payload_time": 5.0, "damping": 1e-2, "posture_kp": 25.0, "posture_kd": 10.0,
                "title": "Franka Emika Panda traces a 10 cm circle; 2 kg payload at t = 5 s"}
#: Settings of the resolution through the Jacobian, shared by every task-space controller.
_TASK_OPTIONS = ("damping", "posture_kp", "posture_kd")
_STARTUP = 1.0


# ----------------------------------------------------------------------------------------------
# the two-link arm in task space


def cartesian_trajectory(case: int = 1, **arm_params) -> JointImage:
    """The tip path of ``case``: the paper's joint trajectory under the forward kinematics of
    the arm (``l1``, ``l2`` may be overridden)."""
    arm = paper.arm(**arm_params)
    return JointImage(paper.trajectory(case), arm.kinematics())


_RUN_NAMES = ("dt", "duration", "substeps", "noise_variant", "noise_sigma", "seed", "velocity",
              "disturbance_amplitude", "disturbance_frequency", "disturbance_phase")
_ARM_NAMES = tuple(paper.ARM_PARAMS) + ("payload", "payload_time")


def cartesian_overrides(controller: str, owner: str = "run_cartesian") -> tuple[str, ...]:
    """The overrides :func:`run_cartesian` takes with ``controller``: its task-space gains,
    then the run's and the arm's.

    Raises:
        ParameterError: ``controller`` is not one of :data:`CARTESIAN_CONTROLLERS`.
    """
    name = v.check_choice(owner, "controller", controller, CARTESIAN_CONTROLLERS)
    return task_space_parameters(name) + _RUN_NAMES + _ARM_NAMES


def run_cartesian(case: int, controller: str, **overrides) -> Result:
    """Simulate one task-space controller on a Cartesian case of the paper's arm.

    Args:
        case: the paper's case (1, 2 or 3) whose joint trajectory's image the tip follows; the
            issue's Cartesian case is 1.
        controller: ``"antsm"``, ``"cntsm"``, ``"ntsm"`` or ``"tdc"`` (task-space forms).
        **overrides: the controller's parameters by their paper names (``k, a, rho1, ...``,
            ``damping`` [m], ``posture_kp``, ``posture_kd``, ``M_bar``, ``L``...), the arm's
            (``l1, l2, m1, m2, g, Fv, Fc, payload, payload_time``) and the run's, as in
            :func:`tdcontrol.paper.run`.

    Returns:
        A :class:`~tdcontrol.simulation.Result` with ``x``, ``x_d``; ``info.case`` is the
        case.
    """
    own = "run_cartesian"
    name = v.check_choice(own, "controller", controller, CARTESIAN_CONTROLLERS)
    law = task_space_parameters(name)
    allowed = law + _RUN_NAMES + _ARM_NAMES
    v.check_no_unknown(own, overrides, allowed, what="override")
    s = paper.case_settings(case, **overrides)
    arm = paper.arm(**{k: overrides[k] for k in _ARM_NAMES if k in overrides})
    gains = {k: val for k, val in overrides.items() if k in law}
    base = {k: paper.PAPER_GAINS[k] for k in ("M_bar", "L")}
    ctrl = build_task_space(name, arm.kinematics(), dt=s.dt, **{**base, **gains})
    sigma = v.check_number(own, "noise_sigma", s.noise_sigma, lo=0.0)
    noise = MeasurementNoise(sigma, s.noise_variant) if sigma > 0 else None
    dist = SineDisturbance(s.disturbance_amplitude, s.disturbance_frequency,
                           s.disturbance_phase)
    traj = JointImage(paper.trajectory(case), arm.kinematics())
    q0 = paper.trajectory(case).sample(0.0)[0]
    info = RunInfo(case=case, noise_variant=s.noise_variant if noise is not None else None)
    return simulate(arm, ctrl, traj, duration=s.duration, dt=s.dt,
                    substeps=s.substeps, q0=q0, disturbance=dist, noise=noise,
                    seed=s.seed, velocity=s.velocity, info=info)


def with_end_effector(result: Result, kinematics, trajectory) -> Result:
    """``result`` with the end-effector series ``x = x(q)`` and ``x_d`` sampled from the
    Cartesian ``trajectory``: a joint-space run measured in task space."""
    return dataclasses.replace(result, x=kinematics.positions(result.q),
                               x_d=trajectory.sample(result.t)[0])


def joint_space_cartesian(case: int, controller: str, **overrides) -> Result:
    """:func:`tdcontrol.paper.run` of a joint-space controller, with its tip path measured
    against :func:`cartesian_trajectory` (``x``, ``x_d``), for the comparison of both spaces."""
    result = paper.run(case, controller, **overrides)
    arm_params = {k: overrides[k] for k in ("l1", "l2") if k in overrides}
    traj = cartesian_trajectory(case, **arm_params)
    return with_end_effector(result, traj.kinematics, traj)


# ----------------------------------------------------------------------------------------------
# panda-circle

_CIRCLE_NAMES = ("radius", "frequency") + _TASK_OPTIONS
#: The joint-space scenario whose plant, settings and ``M_bar`` ``panda-circle`` shares.
BASE_SCENARIO = "panda-payload"
_PAYLOAD_SCENARIO = BASE_SCENARIO


@functools.lru_cache(maxsize=4)
def _panda_M_bar() -> tuple:
    return tuple(scenarios.scenario_M_bar(_PAYLOAD_SCENARIO)["M_bar"])


def _home() -> np.ndarray:
    return np.array(scenarios.info(_PAYLOAD_SCENARIO).points[0])


def panda_circle_trajectory(kinematics=None, *, radius: float = PANDA_CIRCLE["radius"],
                            frequency: float = PANDA_CIRCLE["frequency"],
                            duration: float = PANDA_CIRCLE["duration"]) -> Circle:
    """The circle of ``panda-circle``: through the flange's position at the home pose (where
    it starts, at rest), in the vertical y-z plane, ``radius`` [m], ``frequency`` [Hz]."""
    if kinematics is None:
        kinematics = robots.load("panda").kinematics()
    start = kinematics.position(_home())
    u, w = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    return Circle(start - radius * u, radius, frequency, duration, u=u, w=w,
                  ramp=PANDA_CIRCLE["ramp"])


def _shared_settings(overrides) -> dict:
    """The run, plant, model and gain-rule overrides of ``panda-circle``: what no controller
    has as a gain (and no noise: the circle runs without)."""
    gain_names = set().union(*scenarios.CONTROLLER_PARAMETERS.values())
    return {k: val for k, val in overrides.items() if k in scenarios.OVERRIDES
            and k not in gain_names and k not in ("noise_sigma", "noise_variant")}


def panda_circle_settings(**overrides) -> ScenarioSettings:
    """The settings of ``panda-circle`` after ``overrides`` (as for :func:`run_panda_circle`;
    the gains and the circle's own options are not settings and are ignored here): those of
    :data:`BASE_SCENARIO` with the circle's payload (2 kg at 5 s), as a
    :class:`~tdcontrol.cases.settings.ScenarioSettings`.

    Raises:
        ParameterError: a value out of range.
        MissingDependency: the ``robots`` extra is not installed.
    """
    shared = _shared_settings(overrides)
    shared.setdefault("payload_mass", PANDA_CIRCLE["payload_mass"])
    shared.setdefault("payload_time", PANDA_CIRCLE["payload_time"])
    return scenarios.scenario_settings(BASE_SCENARIO, **shared)


def _panda_controller(name, plant, nominal, kin, s, gains, M_bar, task_opts):
    lim = plant.torque_limit
    common = {"dt": s.dt, "tau_max": gains.pop("tau_max", lim)}
    if name == "computed-torque":
        return build_task_space(name, kin, model=nominal, **task_opts, **common, **gains)
    common["M_bar"] = gains.pop("M_bar", M_bar)
    common["L"] = gains.pop("L", s.dt)
    if name in JOINT_VARIANTS:
        return build(JOINT_VARIANTS[name], plant.n, **common, **gains)
    return build_task_space(name, kin, **task_opts, **common, **gains)


def run_panda_circle(controller: str = "antsm", *, progress=None, **overrides) -> Result:
    """Simulate one controller on ``panda-circle`` (module docstring).

    Args:
        controller: one of :data:`PANDA_CIRCLE_CONTROLLERS`.
        **overrides: the circle (``radius`` [m], ``frequency`` [Hz]), the resolution
            (``damping`` [m], ``posture_kp`` [1/s^2], ``posture_kd`` [1/s]), the controller's
            gains by their paper names, and the run, plant, model and gain-rule settings of
            :func:`tdcontrol.scenarios.run_scenario` (``duration``, ``payload_mass``,
            ``mass_scale``, ``time_scale``, ...).
        progress: ``progress(done, total)`` [samples] during the simulation (see
            :func:`tdcontrol.simulate`), or None.

    Returns:
        A :class:`~tdcontrol.simulation.Result` with ``x``, ``x_d``; ``info.scenario`` holds
        the scenario's settings and windows, ``info.tde`` the ``M_bar``.

    Raises:
        ParameterError: unknown controller or override, or a value out of range.
        MissingDependency: the ``robots`` extra is not installed.
    """
    own = "run_panda_circle"
    name = v.check_choice(own, "controller", controller, PANDA_CIRCLE_CONTROLLERS)
    law = JOINT_VARIANTS.get(name, name)
    # The run, plant, model and gain-rule settings: what no controller has as a gain.
    shared = _shared_settings(overrides)
    gain_overrides = {k: val for k, val in overrides.items()
                      if k in scenarios.CONTROLLER_PARAMETERS[law]}
    circle_opts = {k: val for k, val in overrides.items() if k in _CIRCLE_NAMES}
    stray = sorted(set(overrides) - set(shared) - set(gain_overrides) - set(circle_opts))
    if stray:
        names = sorted(set(scenarios.OVERRIDES) | set(_CIRCLE_NAMES))
        raise ParameterError(f"{own}: unknown or inapplicable override {stray[0]!r} for "
                             f"{name!r}; overrides: {', '.join(names)}", owner=own,
                             name=stray[0], value=overrides[stray[0]])
    s = panda_circle_settings(**shared)
    gains = scenarios.scenario_gains(_PAYLOAD_SCENARIO, law, **gain_overrides,
                                     **{k: shared[k] for k in ("error_scale", "time_scale")
                                        if k in shared})
    task_opts = {k: circle_opts.get(k, PANDA_CIRCLE[k]) for k in _TASK_OPTIONS}
    radius = v.check_number(own, "radius", circle_opts.get("radius", PANDA_CIRCLE["radius"]),
                            lo=0.0, lo_open=True)
    frequency = v.check_number(own, "frequency",
                               circle_opts.get("frequency", PANDA_CIRCLE["frequency"]),
                               lo=0.0, lo_open=True)

    d = s.as_dict()  # per-joint values as lists, as the plant and the record take them
    plant = robots.load("panda", damping=d["Fv"], frictionloss=d["Fc"],
                        payload_mass=s.payload_mass, payload_time=s.payload_time,
                        payload_offset=d["payload_offset"])
    nominal = plant.nominal(mass_scale=s.mass_scale, friction_scale=d["friction_scale"])
    kin = plant.kinematics()
    home = _home()
    circle = panda_circle_trajectory(kin, radius=radius, frequency=frequency,
                                     duration=PANDA_CIRCLE["duration"])
    M_bar = np.asarray(_panda_M_bar())
    ctrl = _panda_controller(name, plant, nominal, kin, s, gains, M_bar, task_opts)
    t = np.arange(round(s.duration / s.dt) + 1) * s.dt
    reference = joint_reference(kin, circle, home, t) if name in JOINT_VARIANTS else circle
    dist = SineDisturbance(d["disturbance_amplitude"], d["disturbance_frequency"],
                           d["disturbance_phase"])
    limit = plant.torque_limit
    scenario = {
        "name": PANDA_CIRCLE["name"], "robot": "panda", "title": PANDA_CIRCLE["title"],
        "controller": name, "radius": radius, "frequency": frequency, **task_opts,
        "circle": circle.to_dict(), "payload_mass": s.payload_mass,
        "payload_time": s.payload_time, "Fv": d["Fv"], "Fc": d["Fc"],
        "disturbance_amplitude": d["disturbance_amplitude"],
        "mass_scale": s.mass_scale, "friction_scale": d["friction_scale"],
        "error_scale": s.error_scale, "time_scale": s.time_scale,
        "torque_limit": None if limit is None else np.asarray(limit).tolist(),
        "windows": {k: list(w) for k, w in _windows(s).items()},
    }
    tde = None if name == "computed-torque" else {"M_bar": M_bar.tolist(),
                                                  "source": _PAYLOAD_SCENARIO}
    result = simulate(plant, ctrl, reference, duration=s.duration, dt=s.dt,
                      substeps=s.substeps, q0=home, disturbance=dist, seed=s.seed,
                      velocity=s.velocity, info=RunInfo(scenario=scenario, tde=tde),
                      progress=progress)
    if name in JOINT_VARIANTS:
        result = with_end_effector(result, kin, circle)
    return result


def _windows(s) -> dict:
    t_end, t_p = s.duration, s.payload_time
    if s.payload_mass <= 0.0 or t_p >= t_end:
        return {"after start-up": (min(_STARTUP, 0.5 * t_end), t_end)}
    return {"before payload": (min(_STARTUP, 0.5 * t_p), t_p), "after payload": (t_p, t_end)}


def position_table(results) -> dict:
    """``{controller: {window: position RMSE [mm]}}`` of runs carrying ``x``, ``x_d``, over
    each run's ``info.scenario["windows"]`` (or ``t >= 1 s`` without them)."""
    out = {}
    for key, res in results.items():
        windows = (res.info.scenario or {}).get("windows") or {
            "after 1 s": (_STARTUP, float(res.t[-1]))}
        out[key] = {label: position_rmse(res, tuple(w)) for label, w in windows.items()}
        if not math.isfinite(sum(out[key].values())):
            out[key] = {label: None for label in windows}
    return out


#: Every override :func:`run_panda_circle` accepts.
PANDA_CIRCLE_OVERRIDES = tuple(sorted(
    (set(scenarios.OVERRIDES) - {"noise_sigma", "noise_variant"}) | set(_CIRCLE_NAMES)))

scenarios.register_task_scenario(scenarios.TaskScenarioSpec(
    name=PANDA_CIRCLE["name"], robot="panda", kind="circle", title=PANDA_CIRCLE["title"],
    duration=PANDA_CIRCLE["duration"], controllers=PANDA_CIRCLE_CONTROLLERS,
    overrides=PANDA_CIRCLE_OVERRIDES, run=run_panda_circle))
