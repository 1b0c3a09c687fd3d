"""What :func:`~tdcontrol.simulate` and :func:`~tdcontrol.simulate_batch` do before they run.

:func:`prepare` checks the arguments both take (the trajectory and the noise, the time grid,
the velocity source, the bounds and the delays) and returns them as :class:`CommonInputs`,
which also turns them into what the compiled loops take (the bounds array, the velocity mode,
a disturbance's kernel arrays, a run's noise) and into the settings record of a result.
:func:`prepare_run` adds what one run of ``simulate`` needs: the plant and controller checks,
the sampled reference, the initial state and the arrays, as a :class:`PreparedRun`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import _validate as v
from ..controllers.base import Controller
from ..errors import ParameterTypeError
from ..plants.base import Plant
from ..signals import Disturbance, MeasurementNoise
from ..trajectories import GridSamples, Trajectory, sample_grid
from . import _loop
from .effects import FX_ELASTIC, PlantEffects, effects_kernel

__all__ = ["VELOCITY_SOURCES", "DEFAULT_BOUNDS", "DELAY_NAMES", "velocity_mode", "check_delay",
           "check_instance", "model_kernel", "CommonInputs", "prepare", "PreparedRun",
           "prepare_run"]

VELOCITY_SOURCES = ("difference", "measured")
DEFAULT_BOUNDS = {"q_max": 100.0, "dq_max": 1e4, "tau_max": 1e9}
#: The loop delays :func:`simulate` takes [samples], by their keyword names.
DELAY_NAMES = ("measurement_delay", "actuation_delay")


def velocity_mode(velocity: str, noise: MeasurementNoise | None) -> int:
    """Where the controller's velocity comes from (``_loop.VEL_*``): a velocity sensor, clean
    differences (noise variant A keeps the noise out of the derivatives) or differences of the
    noisy measurement."""
    if velocity == "measured":
        return _loop.VEL_MEASURED
    if noise is not None and noise.variant == "A":
        return _loop.VEL_CLEAN_DIFFERENCE
    return _loop.VEL_DIFFERENCE


def check_delay(own: str, name: str, value) -> int:
    """A measurement or actuation delay [samples]: a whole number in
    ``[0, MAX_DELAY_SAMPLES]``."""
    return v.check_int(own, name, value, lo=0, hi=_loop.MAX_DELAY_SAMPLES)


def check_instance(own: str, name: str, obj, cls, optional: bool = False):
    """``obj`` if it is a ``cls`` (or None, when ``optional``); else ParameterTypeError."""
    if isinstance(obj, cls) or (optional and obj is None):
        return obj
    either = " or None" if optional else ""
    raise ParameterTypeError(f"{own}.{name} must be a {cls.__name__}{either}, got "
                             f"{type(obj).__name__}", owner=own, name=name, value=obj)


def model_kernel(controller: Controller):
    """The compiled kernel ``(kind, p)`` of a model-based controller's model (without its
    friction when the controller leaves it out), or None when the model has none."""
    model = controller.model
    if not controller.include_friction and hasattr(model, "without_friction"):
        model = model.without_friction()
    return model.kernel() if hasattr(model, "kernel") else None


@dataclass(frozen=True, slots=True, eq=False)
class CommonInputs:
    """The checked arguments of ``simulate`` and ``simulate_batch`` that every run shares.

    Attributes:
        own: the caller's name, for messages. n: joints. trajectory, noise: as given.
        dt [s], steps (the run has ``steps + 1`` samples), duration [s], substeps, velocity:
            checked. bounds: the divergence thresholds, defaults filled in.
        measurement_delay, actuation_delay: [samples].
        bounds_arr: ``(q_max, dq_max, tau_max)`` for the loop. vel_mode: ``_loop.VEL_*``.
    """

    own: str
    n: int
    trajectory: Trajectory
    noise: MeasurementNoise | None
    dt: float
    steps: int
    duration: float
    substeps: int
    velocity: str
    bounds: dict
    measurement_delay: int
    actuation_delay: int
    bounds_arr: np.ndarray
    vel_mode: int

    @property
    def delays(self) -> tuple[int, int]:
        """``(measurement_delay, actuation_delay)`` [samples]."""
        return self.measurement_delay, self.actuation_delay

    def disturbance_spec(self, disturbance: Disturbance, n: int):
        """``disturbance``'s kernel arrays; a callable one tabulated on the grid of RK4
        stages (the times ``j dt / (2 substeps)``), which only those need."""
        times = (np.arange(2 * self.steps * self.substeps + 1) * (self.dt / self.substeps / 2.0)
                 if disturbance.needs_stage_grid else np.zeros(0))
        return disturbance.kernel_spec(n, times)

    def noise_samples(self, seed: int | None) -> np.ndarray:
        """A run's measurement noise, shape (steps + 1, n), drawn from
        ``numpy.random.default_rng(seed)``; shape (0, n) without noise."""
        if self.noise is None:
            return np.zeros((0, self.n))
        return self.noise.sample(np.random.default_rng(seed), self.steps + 1, self.n)

    def settings(self, head: dict, inputs: dict, extra: dict | None = None,
                 delays: bool = True) -> dict:
        """The settings record of a result (JSON-able, in the order files are written):
        ``head``, the trajectory and the time grid, ``inputs``, the velocity and the bounds,
        ``extra``, the integrator and (with ``delays``) the delays."""
        out = {**head, "trajectory": self.trajectory.to_dict(), "duration": self.duration,
               "dt": self.dt, "substeps": self.substeps, **inputs, "velocity": self.velocity,
               "bounds": self.bounds}
        if extra:
            out.update(extra)
        out["integrator"] = "rk4"
        if delays:
            out["measurement_delay"] = self.measurement_delay
            out["actuation_delay"] = self.actuation_delay
        return out


def prepare(own: str, trajectory, noise, *, n: int, joints: str | None, controller_dt: float,
            dt, duration, substeps, velocity, bounds, measurement_delay,
            actuation_delay) -> CommonInputs:
    """Check the shared arguments of ``own`` (``"simulate"`` or ``"simulate_batch"``).

    ``joints`` ends the message of a trajectory with other than ``n`` joints (``"plant has"``,
    ``"the controller"``); None skips that check (a task-space reference is Cartesian).
    ``dt`` defaults to ``controller_dt`` and must equal it.
    """
    check_instance(own, "trajectory", trajectory, Trajectory)
    check_instance(own, "noise", noise, MeasurementNoise, optional=True)
    if joints is not None and trajectory.n != n:
        raise v.ShapeError(f"{own}: trajectory has n = {trajectory.n} joints, {joints} {n}",
                           owner=own, name="trajectory", value=trajectory.n)
    if dt is None:
        dt = controller_dt
    dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
    if not math.isclose(dt, controller_dt, rel_tol=1e-12):
        raise v.ParameterError(
            f"{own}.dt must equal the controller's dt = {v.fmt(controller_dt)} s, got {v.fmt(dt)}",
            owner=own, name="dt", value=dt)
    steps = v.check_sample_count(own, duration, dt)
    duration = v.check_number(own, "duration", duration)
    if not trajectory.covers(duration):
        raise v.ParameterError(
            f"{own}.trajectory ends at t = {v.fmt(trajectory.duration)} s, shorter than "
            f"duration = {v.fmt(duration)} s", owner=own, name="trajectory", value=duration)
    substeps = v.check_substeps(own, substeps)
    velocity = v.check_choice(own, "velocity", velocity, VELOCITY_SOURCES)
    measurement_delay = check_delay(own, "measurement_delay", measurement_delay)
    actuation_delay = check_delay(own, "actuation_delay", actuation_delay)
    bnd = dict(DEFAULT_BOUNDS)
    if bounds is not None:
        v.check_no_unknown(own, bounds, DEFAULT_BOUNDS, what="bound")
        for key, value in bounds.items():
            bnd[key] = v.check_number(own, key, value, lo=0.0, lo_open=True)
    return CommonInputs(own, n, trajectory, noise, dt, steps, duration, substeps, velocity, bnd,
                        measurement_delay, actuation_delay,
                        np.array([bnd["q_max"], bnd["dq_max"], bnd["tau_max"]]),
                        velocity_mode(velocity, noise))


@dataclass(frozen=True, slots=True, eq=False)
class PreparedRun:
    """One run of ``simulate``, checked and converted, ready to dispatch.

    Attributes:
        common: the shared inputs (:class:`CommonInputs`).
        plant, controller, disturbance: as given. throw: checked.
        task_space: the controller has no compiled kernel and tracks a Cartesian reference.
        grid: the reference on the sample grid (memoised, read-only).
        q0, dq0: the initial state. dist: the disturbance's kernel arrays, or None.
        noise_arr: the measurement noise, shape (N+1, n) or (0, n).
        kernel: the plant's compiled kernel ``(kind, p)``, or None; fused: whether the run
            takes the fused compiled loop. model: a model-based controller's model kernel on
            that loop, else ``(0, zeros(1))``.
        settings: the result's settings record, but for ``"loop"``.
        effects: the plant effects' ``(flags, eff)`` (:func:`.effects.effects_kernel`).
    """

    common: CommonInputs
    plant: Plant
    controller: Controller
    disturbance: Disturbance | None
    throw: bool
    task_space: bool
    grid: GridSamples
    q0: np.ndarray
    dq0: np.ndarray
    dist: object
    noise_arr: np.ndarray
    kernel: tuple | None
    fused: bool
    model: tuple
    settings: dict
    effects: tuple


def prepare_run(plant, controller, trajectory, *, duration, dt, substeps, q0, dq0, disturbance,
                noise, seed, velocity, bounds, measurement_delay, actuation_delay, throw,
                progress: Callable | None, effects: PlantEffects | None = None) -> PreparedRun:
    """Check the arguments of :func:`~tdcontrol.simulate` and build its run's arrays."""
    own = "simulate"
    check_instance(own, "plant", plant, Plant)
    check_instance(own, "controller", controller, Controller)
    check_instance(own, "trajectory", trajectory, Trajectory)
    check_instance(own, "disturbance", disturbance, Disturbance, optional=True)
    check_instance(own, "noise", noise, MeasurementNoise, optional=True)
    if progress is not None and not callable(progress):
        raise ParameterTypeError(f"{own}.progress must be a callable or None, got "
                                 f"{type(progress).__name__}", owner=own, name="progress",
                                 value=progress)
    n = controller.n
    # A task-space controller has no compiled kernel and tracks a Cartesian trajectory.
    task_space = not controller.has_kernel
    if plant.n != n:
        raise v.ShapeError(f"{own}: controller has n = {n} joints, plant has {plant.n}",
                           owner=own, name="controller", value=n)
    if task_space:
        _check_task_space(own, trajectory, q0)
    run = prepare(own, trajectory, noise, n=n, joints=None if task_space else "plant has",
                  controller_dt=controller.dt, dt=dt, duration=duration, substeps=substeps,
                  velocity=velocity, bounds=bounds, measurement_delay=measurement_delay,
                  actuation_delay=actuation_delay)
    throw = v.check_bool(own, "throw", throw)
    if seed is not None:
        seed = v.check_int(own, "seed", seed, lo=0)
    steps, substeps = run.steps, run.substeps
    # The log, the reference (and the three samples it is stacked from), the noise and, for
    # callable disturbances, a table on the grid of RK4 stages: refused before any of it is
    # allocated.
    stages = 2 * steps * substeps + 1 if disturbance is not None and \
        disturbance.needs_stage_grid else 0
    v.check_memory(own, "duration", run.duration,
                   8.0 * ((_loop.N_LOG + 7) * (steps + 1) * n + steps + stages * (n + 1)),
                   f"{steps + 1} samples x {n} joints, {stages} disturbance stages",
                   "shorten duration, raise dt or lower substeps")
    # Memoised by value and read-only: a repeated reference is not sampled again.
    grid = sample_grid(trajectory, steps, run.dt)
    q0 = _read_only(grid.q_d[0] if q0 is None else v.check_array(own, "q0", q0, (n,)))
    dq0 = _read_only(np.zeros(n) if dq0 is None else v.check_array(own, "dq0", dq0, (n,)))
    kernel = plant.kernel()
    fused = kernel is not None and not task_space
    fx = effects_kernel(own, effects, n)
    check_effects_loop(own, effects, fx[0], fused, plant)
    settings = run.settings(
        {"plant": {"name": type(plant).__name__, "repr": repr(plant),
                   # for figures and tables that name the joints (plants that have names)
                   **({"joint_names": [str(x) for x in plant.joint_names]}
                      if getattr(plant, "joint_names", None) is not None else {})},
         "controller": {"name": controller.name, **controller.params()}},
        {"disturbance": None if disturbance is None else disturbance.to_dict(),
         "noise": None if noise is None else noise.to_dict(), "seed": seed,
         # only when on: a run without effects keeps the record it always had
         **({"effects": effects.to_dict()} if fx[0] else {})})
    return PreparedRun(run, plant, controller, disturbance, throw, task_space, grid, q0, dq0,
                       None if disturbance is None else run.disturbance_spec(disturbance, n),
                       run.noise_samples(seed), kernel, fused,
                       _model_on_fused_loop(controller, fused), settings, fx)


def check_effects_loop(own: str, effects, flags: int, fused: bool, plant) -> None:
    """Plant effects run on the fused compiled loop (TwoLinkArm, NumbaPlant with a
    joint-space controller) and on plants that apply them per engine step (MuJoCo:
    ``plant.takes_effects``, any controller); ParameterError naming them for a run on another
    plant (a plant written in Python, or a task-space controller on an analytic plant), which
    would otherwise ignore them."""
    if flags & FX_ELASTIC and not fused:
        raise v.ParameterError(
            f"{own}.effects: elastic_joint not supported on {type(plant).__name__} with this "
            "controller; the elastic joint runs on the fused compiled loop only (TwoLinkArm, "
            "NumbaPlant with a joint-space controller)", owner=own, name="effects",
            value=effects)
    if flags and not fused and not getattr(plant, "takes_effects", False):
        names = ", ".join(effects.active)
        raise v.ParameterError(
            f"{own}.effects: {names} not supported on {type(plant).__name__} with this "
            "controller; plant effects run on the fused compiled loop (TwoLinkArm, NumbaPlant "
            "with a joint-space controller) and on MuJoCo plants", owner=own, name="effects",
            value=effects)


# The model kernel's parameters of a model-free run, never read: read-only, as a model's own
# parameters are, so that the fused loop is compiled for one layout of this argument.
_NO_MODEL = np.zeros(1)
_NO_MODEL.setflags(write=False)


def _read_only(x) -> np.ndarray:
    """A read-only float copy of ``x``. Every array the compiled loops only read is passed
    read-only, by ``simulate`` and ``simulate_batch`` alike: numba compiles a function once per
    argument type, and writability is part of the type, so one compiled (and cached) loop then
    serves both."""
    out = np.array(x, dtype=float, order="C")
    out.setflags(write=False)
    return out


def _model_on_fused_loop(controller: Controller, fused: bool) -> tuple:
    if not (fused and controller.model_based):
        return 0, _NO_MODEL
    mk = model_kernel(controller)
    if mk is None:
        raise v.ParameterError(
            "simulate: ComputedTorque.model must have a compiled kernel to run on an "
            "analytic plant", owner="simulate", name="controller")
    return mk


def _check_task_space(own, trajectory, q0):
    if trajectory.n != 3:
        raise v.ShapeError(
            f"{own}: a task-space controller tracks an end-effector trajectory of n = 3 "
            f"(x, y, z) [m], got a trajectory with n = {trajectory.n}", owner=own,
            name="trajectory", value=trajectory.n)
    if q0 is None:
        raise v.ParameterError(
            f"{own}.q0 is required with a task-space controller (its reference is Cartesian); "
            "pass the initial joint configuration", owner=own, name="q0")
