"""``design``: the first day with a new robot. From a robot description and a sample period to
a run file that works, with the reasons written down.

:func:`design` loads the model (an MJCF or URDF file through
:meth:`~tdcontrol.plants.mujoco.MujocoPlant.from_file`, so the arm is the joints its actuators
drive, or a robot of :mod:`tdcontrol.plants.robots`), then

1. chooses ``M_bar`` for the sampled loop with :func:`~tdcontrol.analysis.suggest_M_bar`, on
   configurations sampled in the region the trajectory visits (plus ``bounds_margin``, inside
   the joint limits), for the velocity estimator the controllers run with (backward
   differences, or the Kalman filter of ``velocity="kalman"``; Levant's differentiator has no
   linear model, so with it ``M_bar`` is chosen for differences and only the verification
   judges it), and reports the predicted acceleration-error poles and the continuous-time
   TDE measure;
2. takes the default gains for ``dt`` (:func:`~tdcontrol.controllers.gains_for_dt`), ``L = dt``
   and the model's torque limits as ``tau_max`` (so the TDE sees the torque actually applied);
3. runs a verification simulation of each controller compared (default TDC and ANTSM) along
   the trajectory, with the latency given (``latency_samples`` of measurement delay, as the
   robot's loop has it): the user's trajectory, or by default a sum of slow sinusoids about
   the home configuration, one frequency per joint, inside the joint limits;
4. judges every joint of the chosen law against ``tolerance`` (RMSE over ``t >= 1 s``, after
   the start-up second): a :class:`Verdict`, "met" or "not met" per joint and overall, with
   the reason and what to try, beside the predicted delay margin of the TDE loop
   (:func:`~tdcontrol.analysis.delay_margin`);
5. writes ``design.toml`` (a run file for ``tdcontrol run --config``, with the gains of every
   law of the family, so ``--controller`` switches without editing), ``design.png`` and
   ``report.md``.

>>> from tdcontrol.studies.design import design                         # doctest: +SKIP
>>> d = design("arm.xml", dt=0.02, out="arm-design")            # doctest: +SKIP
>>> d.verification["antsm"]["saturation"]                       # doctest: +SKIP
>>> d.verdict.met, [j.met for j in d.verdict.joints]            # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _validate as v
from ..analysis import (
    MAX_LATENCY_SAMPLES,
    VELOCITY_ESTIMATORS,
    critical_mu,
    delay_margin,
    suggest_M_bar,
)
from ..controllers import NAMES, build, gains_for_dt, time_scale_for_dt
from ..controllers.estimators import check_estimator
from ..controllers.laws import LAWS
from ..controllers.registry import controller_class, is_model_based
from ..errors import ParameterError
from ..plants import Plant, TwoLinkArm
from ..simulation import Result, simulate
from ..trajectories import Sinusoid, Trajectory

__all__ = ["Design", "Verdict", "JointVerdict", "design", "default_trajectory", "load_plant",
           "saturation", "report", "judge", "model_warnings", "CONTROLLERS", "DEFAULT_TOLERANCE",
           "MAX_SAMPLES"]

_OWN = "design"
#: The controllers a design can choose and compare: the model-free laws of the registry.
CONTROLLERS = tuple(name for name in NAMES if not is_model_based(name))
#: Amplitude [rad] of the default trajectory on a joint with a wide (or no) range.
DEFAULT_AMPLITUDE = 0.4
#: Lowest frequency [Hz] of the default trajectory; joint i moves at BASE * (1 + 0.3 i).
BASE_FREQUENCY = 0.1
#: Default tolerance [rad] of the verdict: the RMSE of each joint over t >= 1 s (1 degree).
DEFAULT_TOLERANCE = math.radians(1.0)
#: The most configurations sampled for M_bar (a bound on time and memory: 7 joints x 100 000
#: samples of M(q) is about 40 MB).
MAX_SAMPLES = 100_000
#: A joint at its torque limit in more than this share of the samples is called saturated.
SATURATED_SHARE = 0.05
#: A TDE loop whose spectral radius exceeds this lags the dynamics (over 20 samples).
SLOW_POLE = 0.95
#: The controller of an unlimited joint gets this finite limit (tau_max must be finite).
UNLIMITED = 1e300
#: The controllers' estimators whose sampled loop the analysis models (M_bar is chosen for
#: them); any other (Levant's) gets the M_bar of backward differences.
ANALYSED = tuple(e for e in VELOCITY_ESTIMATORS if e != "measured")


@dataclass(frozen=True)
class JointVerdict:
    """The verdict on one joint: ``met`` when the run completed and the joint's RMSE over
    ``t >= 1 s`` [rad] is within the tolerance; ``reason`` says why not, ``advice`` what to
    try."""

    name: str
    met: bool
    rmse_after_1s: float
    reason: str = ""
    advice: tuple = ()


@dataclass(frozen=True)
class Verdict:
    """Whether the design tracks, judged on its verification simulation (latency included).

    Attributes:
        met: every joint met the tolerance and the run completed.
        tolerance: [rad], on the RMSE over ``t >= 1 s`` of each joint.
        controller: the law judged (the run file's).
        latency_samples: the latency simulated [samples].
        delay_margin: the predicted :class:`~tdcontrol.analysis.DelayMargin` of ``M_bar``.
        joints: a :class:`JointVerdict` per joint.
        reason: one line: why the design is not met ("" when met).
        advice: what to try, most promising first.
    """

    met: bool
    tolerance: float
    controller: str
    latency_samples: int
    delay_margin: object
    joints: tuple
    reason: str = ""
    advice: tuple = ()

    @property
    def text(self) -> str:
        """``"met"`` or ``"not met"``."""
        return "met" if self.met else "not met"

    def to_dict(self) -> dict:
        """The verdict as plain data (angles in degrees, as the command line shows them)."""
        dm = self.delay_margin
        return {"verdict": self.text, "met": self.met, "controller": self.controller,
                "tolerance_deg": math.degrees(self.tolerance),
                "latency_samples": self.latency_samples,
                "delay_margin_samples": dm.samples, "delay_margin_at_limit": dm.at_limit,
                "worst_poles": [[float(z.real), float(z.imag)] for z in dm.poles],
                "worst_configuration": [float(x) for x in dm.q_worst],
                "reason": self.reason, "advice": list(self.advice),
                "joints": [{"name": j.name, "verdict": "met" if j.met else "not met",
                            "rmse_after_1s_deg": math.degrees(j.rmse_after_1s),
                            "reason": j.reason, "advice": list(j.advice)}
                           for j in self.joints]}


@dataclass(frozen=True)
class Design:
    """What :func:`design` chose, why, and how it verified it.

    Attributes:
        model: the model as given (file or robot name). plant: the plant built from it.
        dt: sample period [s]. substeps: engine steps per sample of the verification.
        controller: the name of the controller written into the run file.
        gains: its gains (paper names); M_bar [kg m^2] (n,); tau_max [N m] (n,) or None.
        suggestion: the :class:`~tdcontrol.analysis.MbarSuggestion`.
        bounds: the sampled region [rad], shape (n, 2).
        time_scale: ``T_s`` of the gain rule at ``dt``.
        trajectory, duration [s]: the verification reference.
        verification: per controller compared, ``{"status", "message", "rmse" [rad],
            "max_abs_error" [rad], "saturation" (fraction of samples with a joint at its
            limit), "saturation_per_joint"}``.
        results: the verification :class:`~tdcontrol.Result` per controller.
        document: the run file (a dict; :func:`tdcontrol.config.dumps` writes it).
        verdict: the :class:`Verdict` on the chosen law.
        latency_samples: the latency designed for and simulated [samples].
        warnings: what the model made the design assume (unactuated joints welded, every
            joint taken for want of actuators), one line each.
        name, joint_names: of the plant (generic ones for a plant without them).
        wall_time: seconds the design took. files: what was written, by role.
        velocity, velocity_options: the controllers' velocity estimator of the verification
            (``docs/estimators.md``; ``"difference"`` and None by default), its options after
            the defaults.
        analysis_velocity: the estimator ``M_bar`` and the delay margin were chosen and
            predicted for: ``velocity`` itself, or ``"difference"`` for ``"levant"`` (no
            linear model: the verification alone judges it).
    """

    model: str
    plant: object
    dt: float
    substeps: int
    controller: str
    gains: dict
    M_bar: np.ndarray
    tau_max: np.ndarray | None
    suggestion: object
    bounds: np.ndarray
    time_scale: float
    trajectory: Trajectory
    duration: float
    verification: dict
    results: dict
    document: dict
    verdict: Verdict | None = None
    latency_samples: int = 0
    warnings: tuple = ()
    name: str = ""
    joint_names: tuple = ()
    wall_time: float = 0.0
    files: dict = field(default_factory=dict)
    velocity: str = "difference"
    velocity_options: dict | None = None
    analysis_velocity: str = "difference"

    @property
    def analysed(self) -> bool:
        """Whether ``M_bar`` was chosen for the estimator the controllers run with (False for
        Levant's differentiator, which the analysis has no linear model of)."""
        return self.analysis_velocity == self.velocity


#: Why a design with Levant's differentiator chooses M_bar for differences (report, CLI).
LEVANT_NOTE = ("M_bar is not from the analysis of velocity='levant': Levant's differentiator "
               "is nonlinear and has no linearisation at rest, so M_bar is chosen for backward "
               "differences and only the verification simulation with the estimator judges it")


def saturation(result: Result, limit) -> tuple[float, np.ndarray]:
    """The fraction of samples at which some joint's torque sits at its limit, and the
    fraction per joint. ``limit`` [N m], shape (n,) (``inf`` where unlimited) or None."""
    if limit is None:
        return 0.0, np.zeros(result.n)
    at = np.abs(result.tau) >= np.asarray(limit) * (1.0 - 1e-9)
    return float(np.mean(np.any(at, axis=1))), np.mean(at, axis=0)


def default_trajectory(plant, amplitude: float = DEFAULT_AMPLITUDE,
                       base_frequency: float = BASE_FREQUENCY) -> Sinusoid:
    """Slow sinusoids about the plant's home configuration, inside its joint limits.

    Joint ``i`` moves at ``base_frequency * (1 + 0.3 i)`` [Hz] (no two joints in step, so every
    coupling of ``M(q)`` is excited) with the amplitude ``min(amplitude, range / 4)`` [rad],
    about the home clipped to keep the motion inside the range.
    """
    n = plant.n
    lim = np.asarray(getattr(plant, "joint_limits", np.full((n, 2), [-np.inf, np.inf])))
    lo, hi = lim[:, 0], lim[:, 1]
    span = np.where(np.isfinite(hi - lo), hi - lo, np.inf)
    amp = np.minimum(amplitude, span / 4.0)
    home = np.asarray(getattr(plant, "home", np.zeros(n)), dtype=float)
    centre = np.clip(home, np.where(np.isfinite(lo), lo + amp, -np.inf),
                     np.where(np.isfinite(hi), hi - amp, np.inf))
    freq = base_frequency * (1.0 + 0.3 * np.arange(n))
    return Sinusoid(amp, freq, 0.0, centre, n=n)


def load_plant(model, dt, joints=None):
    """``(plant, run-file plant table, substeps)`` for ``model`` at ``dt`` [s]: the model's
    timestep is kept when ``dt`` is a whole number of it, else the engine steps ``dt /
    substeps`` with substeps chosen to be no longer than the model's step. ``joints``: the
    arm's joint names in a model file (default: the joints its actuators drive)."""
    from ..plants.mujoco import MujocoPlant

    if isinstance(model, Plant):
        # A plant object: the two-link arm can be named in a run file, others cannot.
        table = ({"kind": "two-link", **model.params()} if isinstance(model, TwoLinkArm)
                 else None)
        if joints is not None:
            raise ParameterError(f"{_OWN}.joints: a plant object has its joints already; "
                                 "joints selects the arm in a model file", owner=_OWN,
                                 name="joints", value=joints)
        return model, table, 10
    if isinstance(model, str) and not model.lstrip().startswith("<") and not Path(
            model).suffix:
        from ..plants import robots

        if joints is not None:
            raise ParameterError(f"{_OWN}.joints: the robot {model!r} of the catalogue has "
                                 "its arm chosen; joints selects the arm in a model file",
                                 owner=_OWN, name="joints", value=joints)
        plant = robots.load(model)
        return plant, {"kind": "robot", "name": model}, 10
    path = Path(model)
    selection = {} if joints is None else {"joints": list(joints)}
    plant = MujocoPlant.from_file(path, **selection)
    table = {"kind": "mujoco", "file": str(path), **selection}
    step = float(plant.model.opt.timestep)
    ratio = dt / step
    if abs(ratio - round(ratio)) <= 1e-9 * ratio and round(ratio) >= 1:
        return plant, table, int(round(ratio))
    substeps = max(1, math.ceil(ratio - 1e-9))
    plant = MujocoPlant.from_file(path, timestep=None, **selection)
    return plant, {**table, "timestep": "substeps"}, substeps


def model_warnings(plant) -> tuple:
    """What loading the model made the design assume, one line each: every joint taken as the
    arm because the model has no actuators (a gripper's fingers too), and each unactuated
    joint between the world and a joint of the arm, welded at its reference position (the
    design then holds for a robot with that joint fixed, not for one where it moves: an
    acrobot's passive joint, a floating base)."""
    out = []
    if getattr(plant, "selection", "") == "all (no actuators)":
        out.append(f"the model has no actuators: every joint ({', '.join(plant.joint_names)}) "
                   "is taken as the arm; name the arm's joints with --joints (joints=)")
    for passive, arm in getattr(plant, "locked_carrying", ()):
        out.append(f"joint {passive!r} is not actuated and lies between the world and the "
                   f"arm's joint {arm!r}: it is welded at its reference position, so the "
                   "design holds for the robot with it fixed, not where it moves")
    return tuple(out)


def _bounds(plant, trajectory, duration, margin):
    t = np.linspace(0.0, duration, 2001)
    q = trajectory.sample(t)[0]
    lo, hi = q.min(axis=0) - margin, q.max(axis=0) + margin
    lim = np.asarray(getattr(plant, "joint_limits", np.full((plant.n, 2), [-np.inf, np.inf])))
    return np.stack([np.maximum(lo, lim[:, 0]), np.minimum(hi, lim[:, 1])], axis=1)


def _as_list(x):
    arr = np.asarray(x, dtype=float)
    return arr.tolist()


def design(model, dt: float, *, trajectory: Trajectory | None = None,
           duration: float | None = None, controller: str | None = None,
           compare=("tdc", "antsm"), out=None, bounds_margin: float = 0.2,
           n_samples: int = 500, seed: int = 0, criterion: str = "poles",
           latency_samples: int = 0, joints=None,
           tolerance: float = DEFAULT_TOLERANCE, velocity: str = "difference",
           velocity_options: dict | None = None) -> Design:
    """Choose ``M_bar`` and gains for ``model`` at the sample period ``dt``, verify them in
    simulation with the latency given, judge the result, and (with ``out``) write the run
    file, a figure and a report.

    Args:
        model: an MJCF (``.xml``) or URDF (``.urdf``) file, a robot of
            :func:`tdcontrol.plants.robots.available` (``"panda"``), or a :class:`~tdcontrol.Plant`
            (a run file is written only for plants it can name: the two-link arm).
        dt: control sample period [s].
        trajectory: the verification reference (default :func:`default_trajectory`).
        duration: of the verification [s] (default: 10 s, or the trajectory's end if sooner).
        controller: the law written into the run file, one of :data:`CONTROLLERS`; default:
            the one of ``compare`` that completed with the lowest mean RMSE over ``t >= 1 s``
            among those at a torque limit in at most 5 % of the samples (else the lowest).
        compare: the laws simulated for the report (``controller`` is always among them).
        out: a directory to write ``design.toml``, ``design.png`` and ``report.md`` into.
        bounds_margin: [rad] added around the trajectory's range for the ``M_bar`` samples.
        n_samples: configurations sampled for ``M_bar``, 1 to :data:`MAX_SAMPLES`.
        seed, criterion: for :func:`~tdcontrol.analysis.suggest_M_bar`.
        latency_samples: the robot loop's latency [samples], 0 to
            :data:`~tdcontrol.analysis.MAX_LATENCY_SAMPLES`: ``M_bar`` is chosen for it and the
            verification runs with that measurement delay.
        joints: the arm's joint names in a model file (default: the actuated joints).
        tolerance: [rad], the RMSE over ``t >= 1 s`` each joint must meet (default 1 degree).
        velocity, velocity_options: the velocity and acceleration estimator the controllers
            of the verification run with (``docs/estimators.md``): ``"difference"`` (default),
            ``"levant"`` or ``"kalman"``, and its options; verify with the estimator the robot
            will run. ``M_bar`` and the delay margin come from the analysis of that estimator
            (the Kalman filter's lag narrows the stable range of ``M_bar``: critical ``mu``
            0.885 instead of 2.0 without latency at its default options); Levant's
            differentiator has no linear model, so with it ``M_bar`` is chosen for backward
            differences (:data:`LEVANT_NOTE`) and the verification alone judges it. The run
            file does not carry the estimator (run files have no key for it); the report
            names it.

    Returns:
        A :class:`Design`; its :attr:`~Design.verdict` says whether the design tracks.
    """
    start = time.perf_counter()
    dt = v.check_number(_OWN, "dt", dt, lo=0.0, lo_open=True)
    controller, compare = _check_controllers(controller, compare)
    bounds_margin = v.check_number(_OWN, "bounds_margin", bounds_margin, lo=0.0)
    n_samples = v.check_int(_OWN, "n_samples", n_samples, lo=1, hi=MAX_SAMPLES)
    latency = v.check_int(_OWN, "latency_samples", latency_samples, lo=0,
                          hi=MAX_LATENCY_SAMPLES)
    tolerance = v.check_number(_OWN, "tolerance", tolerance, lo=0.0, lo_open=True)
    plant, plant_table, substeps = load_plant(model, dt, joints)
    estimator = check_estimator(_OWN, velocity, velocity_options, plant.n, dt)
    trajectory, duration = _reference(plant, trajectory, duration, dt)
    bounds = _bounds(plant, trajectory, duration, bounds_margin)
    analysed, est = _analysis_estimator(estimator)
    sug, M_bar, margin = _choose_M_bar(plant, dt, latency, bounds, n_samples, seed, criterion,
                                       est)
    tau_max = _torque_limit(plant)
    tde_bw = _tde_bandwidth(margin, latency, dt)
    verification, results = {}, {}
    for name in compare:
        verification[name], results[name] = _verify(plant, name, dt, M_bar, tau_max,
                                                    trajectory, duration, substeps, latency,
                                                    tde_bw, estimator)
    if controller is None:
        controller = _best(verification)
    verdict = judge(verification[controller], controller, _joint_names(plant), tolerance,
                    latency, margin, dt, M_bar)
    verdict = _estimator_advice(verdict, analysed, estimator)
    document = _run_file(controller, dt, duration, substeps, M_bar, tau_max, plant_table,
                         trajectory, latency, tde_bw)
    d = Design(model=model if isinstance(model, str) else str(getattr(model, "name", model)),
               plant=plant, dt=dt, substeps=substeps, controller=controller,
               gains=gains_for_dt(controller, dt, tde_bandwidth=tde_bw),
               M_bar=np.diag(M_bar).copy()
               if _is_diagonal(M_bar) else M_bar, tau_max=tau_max, suggestion=sug,
               bounds=bounds, time_scale=_time_scale(controller, dt, tde_bw),
               trajectory=trajectory,
               duration=duration, verification=verification, results=results,
               document=document, verdict=verdict, latency_samples=latency,
               warnings=model_warnings(plant),
               name=str(getattr(plant, "name", type(plant).__name__)),
               joint_names=_joint_names(plant), velocity=estimator.velocity,
               velocity_options=estimator.options, analysis_velocity=analysed)
    files = {} if out is None else _write(d, Path(out))
    return Design(**{**d.__dict__, "wall_time": time.perf_counter() - start, "files": files})


def _check_controllers(controller, compare) -> tuple:
    """The checked ``controller`` (None: chosen by the verification) and the laws to compare,
    each once, in order, with ``controller`` among them."""
    if controller is not None:
        controller = v.check_choice(_OWN, "controller", controller, CONTROLLERS)
    compare = tuple(dict.fromkeys([*(v.check_choice(_OWN, "compare", c, CONTROLLERS)
                                     for c in compare), *([controller] if controller else [])]))
    return controller, compare


def _analysis_estimator(estimator) -> tuple[str, dict]:
    """The estimator the analysis models for ``estimator`` (an
    :class:`~tdcontrol.controllers.estimators.EstimatorSpec`) and its keywords for
    :func:`~tdcontrol.analysis.suggest_M_bar` and :func:`~tdcontrol.analysis.delay_margin`."""
    # The analysis models the Kalman filter; Levant's differentiator is nonlinear (no model:
    # M_bar for differences, judged by the verification alone).
    analysed = estimator.velocity if estimator.velocity in ANALYSED else "difference"
    est = ({"velocity": analysed, "velocity_options": estimator.options}
           if analysed == "kalman" else {"velocity": analysed})
    return analysed, est


def _choose_M_bar(plant, dt, latency, bounds, n_samples, seed, criterion, est) -> tuple:
    """Step 1 of :func:`design`: the :class:`~tdcontrol.analysis.MbarSuggestion` for the
    sampled loop at ``dt`` [s] with ``latency`` [samples] on configurations in ``bounds``
    [rad], its ``M_bar`` as an (n, n) matrix [kg m^2], and the predicted
    :class:`~tdcontrol.analysis.DelayMargin` of that ``M_bar`` (up to at least 10 samples)."""
    sug = suggest_M_bar(plant, n_samples=n_samples, seed=seed, bounds=bounds,
                        criterion=criterion, latency_samples=latency, dt=dt, **est)
    M_bar = np.asarray(sug.M_bar, dtype=float)
    if M_bar.ndim == 1:
        M_bar = np.diag(M_bar)
    margin = delay_margin(plant, M_bar, dt=dt, n_samples=n_samples, seed=seed, bounds=bounds,
                          max_samples=max(latency + 1, 10), **est)
    return sug, M_bar, margin


def _tde_bandwidth(margin, latency: int, dt: float):
    """The TDE's own bandwidth [rad/s] at the latency designed for, ``-ln(r) / dt`` with
    ``r`` the predicted spectral radius of the TDE loop (``inf`` at ``r = 0``; None where the
    loop is not stable, ``r >= 1``, or the latency is beyond the radii computed): TDC's gains
    stay below it (:func:`~tdcontrol.controllers.gains_for_dt`'s ``tde_bandwidth``)."""
    radius = margin.radii[latency] if latency < len(margin.radii) else 1.0
    return -math.log(radius) / dt if 0.0 < radius < 1.0 else (math.inf if radius <= 0.0
                                                              else None)


def _estimator_advice(verdict: Verdict, analysed: str, estimator) -> Verdict:
    """``verdict``, advising first a smaller ``M_bar`` where it is not met and ``M_bar`` was
    chosen for another estimator than the verification's (Levant's: :data:`LEVANT_NOTE`)."""
    if analysed != estimator.velocity and not verdict.met:
        # M_bar is the differences': the estimator's own limit is unknown to the analysis.
        verdict = dataclasses.replace(verdict, advice=(
            f"a smaller M_bar: it was chosen for backward differences, and velocity="
            f"{estimator.velocity!r} may tolerate less (docs/estimators.md)",
            *verdict.advice))
    return verdict


def _time_scale(controller: str, dt: float, tde_bw) -> float:
    """``T_s`` of the chosen law's gains: the rate's, and for TDC also the TDE's bandwidth."""
    robust = LAWS[controller_class(controller).law].sliding
    return time_scale_for_dt(dt, None if robust else tde_bw)


def _joint_names(plant) -> tuple:
    return tuple(getattr(plant, "joint_names", [f"joint {i + 1}" for i in range(plant.n)]))


def _is_diagonal(M: np.ndarray) -> bool:
    return bool(np.all(M == np.diag(np.diag(M))))


def _reference(plant, trajectory, duration, dt):
    """The verification's trajectory and duration [s] (a whole number of samples)."""
    n = plant.n
    if trajectory is None:
        trajectory = default_trajectory(plant)
    elif not isinstance(trajectory, Trajectory) or trajectory.n != n:
        raise ParameterError(f"{_OWN}.trajectory must be a Trajectory of {n} joints, got "
                             f"{v.fmt(trajectory)}", owner=_OWN, name="trajectory",
                             value=trajectory)
    if duration is None:
        duration = min(10.0, trajectory.duration)
    duration = round(v.check_number(_OWN, "duration", duration, lo=0.0, lo_open=True) / dt) * dt
    return trajectory, duration


def _torque_limit(plant):
    """The model's torque limits [N m] for the controller's ``tau_max``: None when no joint
    has one; a joint without a limit gets :data:`UNLIMITED` (it simulates unlimited)."""
    limit = plant.torque_limit
    if limit is None:
        return None
    limit = np.asarray(limit, dtype=float)
    if not np.isfinite(limit).any():
        return None
    return np.where(np.isfinite(limit), limit, UNLIMITED)


def _verify(plant, name, dt, M_bar, tau_max, trajectory, duration, substeps, latency,
            tde_bw=None, estimator=None):
    """One law's verification run, with the latency as measurement delay and the velocity
    estimator ``estimator`` (an :class:`~tdcontrol.controllers.estimators.EstimatorSpec`, or
    None for backward differences): its record (see :class:`Design`'s ``verification``) and
    its result."""
    est = {} if estimator is None or estimator.velocity == "difference" else {
        "velocity": estimator.velocity, "velocity_options": estimator.options}
    ctrl = build(name, plant.n, dt=dt, M_bar=M_bar, tau_max=tau_max,
                 **gains_for_dt(name, dt, tde_bandwidth=tde_bw), **est)
    res = simulate(plant, ctrl, trajectory, duration=duration, dt=dt, substeps=substeps,
                   measurement_delay=latency)
    frac, per_joint = saturation(res, tau_max)
    m = res.metrics()
    return ({"status": res.status, "message": res.message, "rmse": m["rmse"],
             "rmse_after_1s": m["rmse_after_1s"], "max_abs_error": m["max_abs_error"],
             "saturation": frac, "saturation_per_joint": per_joint.tolist(),
             "lyapunov_share": m["lyapunov_share"],
             "lyapunov_ratio_max": m["lyapunov_ratio_max"]}, res)


def judge(record: dict, controller: str, joint_names, tolerance: float, latency: int,
          margin, dt: float, M_bar) -> Verdict:
    """The :class:`Verdict` on one law's verification ``record`` (see :func:`design`): a joint
    meets the design when the run completed and its RMSE over ``t >= 1 s`` (over the whole run
    when it is shorter) is within ``tolerance`` [rad]. The reasons name what the run and the
    analysis show: a stopped run, a joint at its torque limit, a TDE error beyond the switching
    gain that the paper's Lyapunov argument needs (the record's ``lyapunov_share`` below 1, see
    :func:`tdcontrol.metrics.lyapunov_share`), a latency beyond the predicted delay margin
    ``margin`` (:class:`~tdcontrol.analysis.DelayMargin`)."""
    after = record["rmse_after_1s"] or record["rmse"]
    # A run shorter than the start-up second is judged on its whole RMSE.
    rmse = [x if x is not None else r for x, r in zip(after, record["rmse"], strict=True)]
    stopped = record["status"] != "ok"
    beyond = margin.samples < latency
    tol_deg = math.degrees(tolerance)
    joints = []
    for j, name in enumerate(joint_names):
        err = float(rmse[j]) if rmse[j] is not None else math.inf
        ok = not stopped and math.isfinite(err) and err <= tolerance
        reason, advice = "", []
        if not ok:
            parts = [f"RMSE after 1 s {math.degrees(err):.3g} deg > {tol_deg:g} deg"
                     if not stopped else f"the run stopped: {record['message']}"]
            sat = record["saturation_per_joint"][j]
            if sat > SATURATED_SHARE:
                parts.append(f"at its torque limit in {100 * sat:.0f} % of the samples")
                advice.append("a slower trajectory or a higher torque limit on this joint")
            share = (record.get("lyapunov_share") or [None] * len(joint_names))[j]
            if share is not None and share < 1.0:
                # The paper's stability proof assumes K_min >= |delta| at every instant.
                ratio = (record.get("lyapunov_ratio_max") or [None] * len(joint_names))[j]
                parts.append(f"the TDE error exceeds the switching gain (the hypothesis of the "
                             f"paper's Lyapunov argument) in {100 * (1 - share):.0f} % of the "
                             f"samples, up to {ratio if ratio is not None else math.inf:.3g} "
                             f"times")
            reason = "; ".join(parts)
            advice.append(f"a larger M_bar on joint {name!r} (now {M_bar[j, j]:.3g} kg m^2)"
                          if not beyond else
                          f"a smaller M_bar on joint {name!r} (now {M_bar[j, j]:.3g} kg m^2)")
        joints.append(JointVerdict(name, ok, err, reason, tuple(advice)))
    met = all(jv.met for jv in joints)
    reason, advice = "", ()
    if not met:
        failing = [jv.name for jv in joints if not jv.met]
        reason = (f"{controller}: " + (f"the run stopped ({record['message']})" if stopped else
                  f"{len(failing)} of {len(joints)} joints above {tol_deg:g} deg "
                  f"({', '.join(failing)})"))
        if beyond:
            reason += (f"; the latency ({latency} samples) is beyond the predicted delay "
                       f"margin of this M_bar ({margin.samples} samples)")
        elif latency < len(margin.radii) and margin.radii[latency] > SLOW_POLE:
            # The TDE error shrinks by the spectral radius per sample: near 1 it lags the
            # dynamics for many samples (1 / (1 - r) is its time constant in samples).
            r = float(margin.radii[latency])
            reason += (f"; the TDE loop's slowest predicted pole is {r:.3g}: its error takes "
                       f"about {1.0 / (1.0 - r):.0f} samples to shrink by e")
        advice = (f"a higher sample rate (dt = {dt / 2:g} s), or a lower latency",
                  "a larger M_bar on the joints named (or a smaller one where the latency is "
                  "beyond the delay margin)",
                  "a model-assisted M_bar (tdcontrol.analysis.suggest_M_bar(..., "
                  "structure='full'), or a configuration-dependent M_bar(q))")
    return Verdict(met=met, tolerance=tolerance, controller=controller,
                   latency_samples=latency, delay_margin=margin, joints=tuple(joints),
                   reason=reason, advice=advice)


def _run_file(controller, dt, duration, substeps, M_bar, tau_max, plant_table, trajectory,
              latency, tde_bw=None) -> dict:
    """The run file of a design: the chosen law, with the gains of every law of the family for
    ``dt`` (``[controller.gains.<law>]``), so ``tdcontrol run --config design.toml
    --controller tdc`` switches without editing."""
    ctrl_table = {"name": controller,
                  "M_bar": _as_list(np.diag(M_bar) if _is_diagonal(M_bar) else M_bar)}
    if tau_max is not None:
        ctrl_table["tau_max"] = _as_list(tau_max)
    ctrl_table["gains"] = {name: gains_for_dt(name, dt, tde_bandwidth=tde_bw)
                           for name in CONTROLLERS}
    run = {"duration": duration, "dt": dt, "substeps": substeps}
    if latency:
        run["measurement_delay"] = latency
    return {"label": f"design-{controller}", "run": run, "controller": ctrl_table,
            "plant": None if plant_table is None else dict(plant_table),
            "trajectory": trajectory.to_dict()}


def _best(verification: dict) -> str:
    """The law that tracked best after the start-up (see :func:`design`'s ``controller``)."""

    def score(name):
        rec = verification[name]
        after = [x for x in (rec["rmse_after_1s"] or []) if x is not None]
        rmse = float(np.mean(after)) if after else float(np.mean(rec["rmse"]))
        return (rec["status"] != "ok", rec["saturation"] > 0.05, rmse)

    return min(verification, key=score)


# -- writing -------------------------------------------------------------------------------------


def _write(d: Design, out: Path) -> dict:
    from .. import _atomic
    from ..cases.run_files import dumps

    if d.document["plant"] is None:
        raise ParameterError(f"{_OWN}.out: a run file cannot name a {type(d.plant).__name__}; "
                             "pass out=None, or a model file", owner=_OWN, name="out")
    out.mkdir(parents=True, exist_ok=True)
    doc = {**d.document, "plant": dict(d.document["plant"])}
    if doc["plant"].get("kind") == "mujoco":
        # The run file names the model relative to itself, so the folder can move with it.
        # A model inside the output folder is named relative to the run file (the folder can
        # move); any other by its absolute path.
        path = Path(doc["plant"]["file"]).resolve()
        try:
            doc["plant"]["file"] = str(path.relative_to(out.resolve()))
        except ValueError:
            doc["plant"]["file"] = str(path)
    files = {"run": out / "design.toml", "report": out / "report.md",
             "figure": out / "design.png"}
    _atomic.write_text(files["run"], dumps(doc))
    _atomic.write_text(files["report"], report(d))
    from ..plotting import design_figure, save_figure

    save_figure(design_figure(d), files["figure"])
    return files


def _margin_text(d: Design) -> str:
    dm = d.verdict.delay_margin
    if dm.samples < 0:
        return "none: the loop is predicted unstable without latency"
    more = " or more" if dm.at_limit else ""
    return f"{dm.samples} samples{more} ({1e3 * dm.samples * d.dt:g} ms)"


def _verdict_lines(d: Design) -> list:
    """The report's verdict: overall, per joint, the reasons and what to try, the warnings."""
    vd = d.verdict
    lines = ["## Verdict", "",
             f"**{vd.text}**: `{vd.controller}` with a latency of {vd.latency_samples} "
             f"sample(s), every joint's RMSE over t >= 1 s against {math.degrees(vd.tolerance):g} "
             "deg, in the verification simulation below."]
    if vd.reason:
        lines += ["", f"Reason: {vd.reason}."]
    lines += ["", "| joint | RMSE t >= 1 s [deg] | verdict | reason |", "|---|---|---|---|"]
    for j in vd.joints:
        lines.append(f"| {j.name} | {math.degrees(j.rmse_after_1s):.3g} | "
                     f"{'met' if j.met else 'not met'} | {j.reason} |")
    if vd.advice:
        lines += ["", "What to try:", ""] + [f"- {a}" for a in vd.advice]
    if d.warnings:
        lines += ["", "Warnings:", ""] + [f"- {w}" for w in d.warnings]
    return lines + [""]


def _why(d: Design) -> str:
    """The report's reason for ``M_bar``: the sampled loop of the estimator it was chosen for,
    with its critical ``mu`` for 0 ... 3 samples of latency (:func:`~tdcontrol.analysis.
    critical_mu`, the undamped loop)."""
    kw = {}
    if d.analysis_velocity == "kalman":
        # critical_mu is one direction's: the first joint's options (per-joint lists).
        first = {k: (x[0] if isinstance(x, list) else x) for k, x in d.velocity_options.items()}
        kw = {"velocity": "kalman", "velocity_options": first, "dt": d.dt}
    crit = ", ".join(f"{critical_mu(k, **kw):.3g}" for k in range(4))
    if d.analysis_velocity == "kalman":
        loop = ("with the Kalman filter's acceleration estimate, an all-pole filter of the "
                "position's second difference (docs/estimators.md), and a latency of `d` "
                "samples its characteristic polynomial is `analysis.characteristic_polynomial("
                "mu, d, velocity='kalman')`")
    else:
        loop = ("with backward-difference velocities and a latency of `d` samples its "
                "characteristic polynomial is `z^(d+2) - z^(d+1) + (mu/2)(z + 1)`")
    note = "" if d.analysed else f" ({LEVANT_NOTE}.)"
    return ("- Why: the TDE error of the sampled loop follows a recursion in each "
            f"eigen-direction `mu` of `M(q)^-1 M_bar`; {loop} (the model's damping enters "
            "through the sampled inertia), stable only while `mu` stays below a critical value "
            f"that falls fast with the latency `d` ({crit} for d = 0 ... 3). The rule spreads "
            "`mu` as little as a diagonal can, then scales it into that region with a "
            f"margin, for the latency designed for ({d.latency_samples} samples).{note}")


def _fmt(values, digits=4) -> str:
    return ", ".join(f"{x:.{digits}g}" for x in values)


def report(d: Design) -> str:
    """The Markdown report of a design: what it chose, why, and the verification."""
    plant, sug = d.plant, d.suggestion
    lines = [f"# Design for {d.name} at dt = {d.dt:g} s ({1.0 / d.dt:g} Hz)", ""]
    lines += _verdict_lines(d)
    lines += ["## Plant", "",
              f"- Model: `{Path(d.model).name if Path(d.model).suffix else d.model}`, "
              f"{plant.n} joints: {', '.join(d.joint_names)}.",
              f"- As simulated: `{plant!r}`."]
    locked = getattr(plant, "locked", ())
    if locked:
        lines.append(f"- Locked at their reference position: {', '.join(locked)} (not driven "
                     "by an actuator).")
    lim = d.tau_max
    lines.append("- Torque limits [N m]: " + (_fmt(lim) if lim is not None else "none") +
                 " (from the model's actuators; the controller gets them as `tau_max`, so the "
                 "TDE sees the torque actually applied).")
    lines.append(f"- Verification: {d.substeps} engine step(s) per sample of "
                 f"{d.dt / d.substeps:g} s.")
    lo, hi = sug.poles
    lines += ["", "## M_bar", "",
              f"- `M_bar = diag({_fmt(d.M_bar)})` kg m^2, from `analysis.suggest_M_bar` on "
              f"{len(sug.condition.values)} configurations sampled in the range the "
              "trajectory visits plus a margin, inside the joint limits:",
              "  " + ", ".join(f"[{a:.3g}, {b:.3g}]" for a, b in d.bounds) + " rad.",
              _why(d),
              f"- Predicted poles over the samples: [{lo:.4f}, {hi:.4f}]; worst |pole| "
              f"{sug.worst_pole:.4f}.",
              f"- Predicted delay margin: {_margin_text(d)} (the largest latency at which every "
              "sampled configuration is stable, `analysis.delay_margin`).",
              f"- Continuous-time TDE measure max ||I - M^-1 M_bar||_2 = {sug.value:.4f} "
              f"({'below' if sug.value < 1 else 'not below'} 1: sufficient without latency only, "
              "where a latency leaves the delay margin above as what holds)."]
    lines += ["", "## Gains", "",
              f"- `{d.controller}` (the compared law that tracked best after 1 s without "
              "sitting at a torque limit, unless one was asked for), with the paper's gains "
              f"moved to dt = {d.dt:g} s by "
              f"`controllers.gains_for_dt` (time scale T_s = {d.time_scale:g}: the paper's at "
              "1 kHz, slower below 100 Hz).",
              "- " + ", ".join(f"{k} = {val:.4g}" for k, val in d.gains.items()) + f"; "
              f"L = dt = {d.dt:g} s."]
    if d.velocity != "difference":
        lines.append(f"- Velocity estimator: `velocity={d.velocity!r}`, `velocity_options="
                     f"{d.velocity_options!r}` (docs/estimators.md), in every verification run"
                     + (", and the estimator `M_bar` was chosen for (`analysis.suggest_M_bar(..., "
                        f"velocity={d.velocity!r})`)" if d.analysed else
                        f"; {LEVANT_NOTE}") + ". The run file does not carry it: build the "
                     "controller with `controllers.build(..., velocity=..., "
                     "velocity_options=...)`.")
    lines += ["", "## Verification", "",
              f"{d.duration:g} s along `{d.trajectory.to_dict().get('kind', 'trajectory')}` "
              "from q_d(0) at rest.", "",
              "| controller | status | RMSE per joint [deg] | RMSE t >= 1 s [deg] | "
              "max error [deg] | saturated | K >= abs(delta) |",
              "|---|---|---|---|---|---|---|"]
    for name, rec in d.verification.items():
        rmse = np.degrees(np.asarray(rec["rmse"], dtype=float))
        mx = np.degrees(np.asarray(rec["max_abs_error"], dtype=float))
        after = np.degrees(np.asarray([np.nan if x is None else x
                                       for x in rec["rmse_after_1s"]], dtype=float))
        shares = [x for x in (rec.get("lyapunov_share") or []) if x is not None]
        hyp = f"{100 * min(shares):.0f} % (worst joint)" if shares else "n/a"
        lines.append(f"| {name} | {rec['status']} | {_fmt(rmse, 3)} | {_fmt(after, 3)} | "
                     f"{_fmt(mx, 3)} | {100 * rec['saturation']:.1f} % | {hyp} |")
    lines += ["", "Saturated: the share of samples at which some joint's torque sits at its "
              "limit. K >= abs(delta): the share of samples where the switching gain covers the "
              "TDE error of eq. (16), the hypothesis of the paper's stability proof (n/a for a "
              "law without a switching term).", "", "## Files", "",
              "- `design.toml`: the run file (`tdcontrol run --config design.toml`).",
              "- `design.png`: tracking errors and torques of the verification, and the "
              "predicted poles.", ""]
    return "\n".join(lines)
