"""``simulate()``: sampled-data closed-loop simulation of one run."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np

from .. import _validate as v
from ..controllers.base import Controller
from ..errors import ParameterTypeError, SimulationDiverged
from ..plants.base import Plant
from ..signals import Disturbance, MeasurementNoise
from ..trajectories import GridSamples, Trajectory, sample_grid
from . import _loop, _mujoco_loop
from .result import Result, RunInfo
from .status import divergence_message

__all__ = ["simulate", "VELOCITY_SOURCES", "DEFAULT_BOUNDS"]

VELOCITY_SOURCES = ("difference", "measured")
DEFAULT_BOUNDS = {"q_max": 100.0, "dq_max": 1e4, "tau_max": 1e9}
#: Samples between two calls of ``simulate``'s ``progress`` on the stepping path: at 1 kHz a
#: tenth of a simulated second, a few per wall-clock second of a MuJoCo run.
PROGRESS_CHUNK = 100


def velocity_mode(velocity: str, noise: MeasurementNoise | None) -> int:
    """Where the controller's velocity comes from (``_loop.VEL_*``): a velocity sensor, clean
    differences (noise variant A keeps the noise out of the derivatives) or differences of the
    noisy measurement."""
    if velocity == "measured":
        return _loop.VEL_MEASURED
    if noise is not None and noise.variant == "A":
        return _loop.VEL_CLEAN_DIFFERENCE
    return _loop.VEL_DIFFERENCE


#: The loop delays :func:`simulate` takes [samples], by their keyword names.
DELAY_NAMES = ("measurement_delay", "actuation_delay")


def check_delay(own: str, name: str, value) -> int:
    """A measurement or actuation delay [samples]: a whole number in
    ``[0, MAX_DELAY_SAMPLES]``."""
    return v.check_int(own, name, value, lo=0, hi=_loop.MAX_DELAY_SAMPLES)


def _check_types(plant, controller, trajectory, disturbance, noise):
    own = "simulate"
    checks = (("plant", plant, Plant), ("controller", controller, Controller),
              ("trajectory", trajectory, Trajectory))
    for name, obj, cls in checks:
        if not isinstance(obj, cls):
            raise ParameterTypeError(
                f"{own}.{name} must be a {cls.__name__}, got {type(obj).__name__}",
                owner=own, name=name, value=obj)
    if disturbance is not None and not isinstance(disturbance, Disturbance):
        raise ParameterTypeError(
            f"{own}.disturbance must be a Disturbance or None, got {type(disturbance).__name__}",
            owner=own, name="disturbance", value=disturbance)
    if noise is not None and not isinstance(noise, MeasurementNoise):
        raise ParameterTypeError(
            f"{own}.noise must be a MeasurementNoise or None, got {type(noise).__name__}",
            owner=own, name="noise", value=noise)


def simulate(plant: Plant, controller: Controller, trajectory: Trajectory, *, duration: float,
             dt: float | None = None, substeps: int = 10, q0=None, dq0=None,
             disturbance: Disturbance | None = None, noise: MeasurementNoise | None = None,
             seed: int | None = 0, velocity: str = "difference", bounds: dict | None = None,
             measurement_delay: int = 0, actuation_delay: int = 0,
             throw: bool = False, info: RunInfo | None = None,
             progress: Callable[[int, int], None] | None = None) -> Result:
    """Run ``controller`` on ``plant`` along ``trajectory`` for ``duration`` seconds.

    The controller runs every ``dt`` on the measured position (plus ``noise``) and its torque is
    held (zero-order hold) while the plant integrates with ``substeps`` fixed RK4 steps per
    sample, the disturbance evaluated at every RK4 stage. Analytic plants run in one fused
    compiled loop; engine plants (MuJoCo) step in their engine, the controller kernel called
    once per sample: for a MuJoCo plant and a model-free controller in one compiled call as
    well (:mod:`._mujoco_loop`, the same bits), otherwise from Python.
    ``Result.settings["loop"]`` says which ran: ``"fused"``, ``"engine"`` or ``"python"``.

    Args:
        plant: the robot. controller: a :class:`~tdcontrol.controllers.Controller`.
        trajectory: the reference; it must cover ``[0, duration]``.
        duration: [s], > 0; the run has ``N = round(duration / dt)`` steps, ``N + 1`` samples.
        dt: control sample period [s]; default the controller's.
        substeps: RK4 steps per sample (>= 1).
        q0, dq0: initial state [rad], [rad/s]; default ``q0 = q_d(0)``, ``dq0 = 0``.
        disturbance: ``tau_d(t)`` [N m] of eq. (1), or None.
        noise: position-measurement noise, or None.
        seed: seed of the ``numpy.random.Generator`` that draws the noise.
        velocity: ``"difference"`` (backward differences, the paper) or ``"measured"``
            (a velocity sensor giving the true velocity).
        bounds: divergence thresholds ``{"q_max": rad, "dq_max": rad/s, "tau_max": N m}``.
        measurement_delay: [samples], 0 to 1000: at sample ``k`` the controller sees the
            measurement of sample ``k - measurement_delay`` (the first one before that), as
            from a sensor bus or a filter with that latency.
        actuation_delay: [samples], 0 to 1000: the torque commanded at sample ``k`` acts from
            sample ``k + actuation_delay`` on (zero torque before the first one arrives);
            ``Result.tau`` is the torque that acts. The controller's TDE still uses the torque
            it commanded: it does not know the delay.
        throw: raise :class:`SimulationDiverged` (carrying the partial result) on divergence.
        info: what the run is made for (:class:`RunInfo`), carried by the result.
        progress: called as ``progress(done, total)`` [samples] for a progress display:
            every :data:`PROGRESS_CHUNK` samples on the stepping path (engine plants, which
            take seconds), before and after the compiled loop (which takes milliseconds and
            never calls Python while it runs).

    Returns:
        A :class:`Result`.
    """
    own = "simulate"
    _check_types(plant, controller, trajectory, disturbance, noise)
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
    elif trajectory.n != n:
        raise v.ShapeError(f"{own}: trajectory has n = {trajectory.n} joints, plant has {n}",
                           owner=own, name="trajectory", value=trajectory.n)
    if dt is None:
        dt = controller.dt
    dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
    if not math.isclose(dt, controller.dt, rel_tol=1e-12):
        raise v.ParameterError(
            f"{own}.dt must equal the controller's dt = {v.fmt(controller.dt)} s, got {v.fmt(dt)}",
            owner=own, name="dt", value=dt)
    steps = v.check_sample_count(own, duration, dt)
    duration = v.check_number(own, "duration", duration)
    if not trajectory.covers(duration):
        raise v.ParameterError(
            f"{own}.trajectory ends at t = {v.fmt(trajectory.duration)} s, shorter than "
            f"duration = {v.fmt(duration)} s", owner=own, name="trajectory", value=duration)
    substeps = v.check_substeps(own, substeps)
    velocity = v.check_choice(own, "velocity", velocity, VELOCITY_SOURCES)
    throw = v.check_bool(own, "throw", throw)
    measurement_delay = check_delay(own, "measurement_delay", measurement_delay)
    actuation_delay = check_delay(own, "actuation_delay", actuation_delay)
    if seed is not None:
        seed = v.check_int(own, "seed", seed, lo=0)
    bnd = dict(DEFAULT_BOUNDS)
    if bounds is not None:
        v.check_no_unknown(own, bounds, DEFAULT_BOUNDS, what="bound")
        for key, value in bounds.items():
            bnd[key] = v.check_number(own, key, value, lo=0.0, lo_open=True)

    # The log, the reference (and the three samples it is stacked from), the noise and, for
    # callable disturbances, a table on the grid of RK4 stages: refused before any of it is
    # allocated.
    stages = 2 * steps * substeps + 1 if disturbance is not None and \
        disturbance.needs_stage_grid else 0
    v.check_memory(own, "duration", duration,
                   8.0 * ((_loop.N_LOG + 7) * (steps + 1) * n + steps + stages * (n + 1)),
                   f"{steps + 1} samples x {n} joints, {stages} disturbance stages",
                   "shorten duration, raise dt or lower substeps")
    # Memoised by value and read-only: a repeated reference is not sampled again.
    grid = sample_grid(trajectory, steps, dt)
    t, ref = grid.t, grid.ref
    q0 = grid.q_d[0].copy() if q0 is None else v.check_array(own, "q0", q0, (n,))
    dq0 = np.zeros(n) if dq0 is None else v.check_array(own, "dq0", dq0, (n,))
    dist = None
    if disturbance is not None:
        stage_times = (np.arange(2 * steps * substeps + 1) * (dt / substeps / 2.0)
                       if disturbance.needs_stage_grid else np.zeros(0))
        dist = disturbance.kernel_spec(n, stage_times)
    rng = np.random.default_rng(seed)
    noise_arr = (noise.sample(rng, steps + 1, n) if noise is not None else np.zeros((0, n)))
    vel_mode = velocity_mode(velocity, noise)

    settings = {
        "plant": {"name": type(plant).__name__, "repr": repr(plant)},
        "controller": {"name": controller.name, **controller.params()},
        "trajectory": trajectory.to_dict(),
        "duration": duration, "dt": dt, "substeps": substeps,
        "disturbance": None if disturbance is None else disturbance.to_dict(),
        "noise": None if noise is None else noise.to_dict(),
        "seed": seed, "velocity": velocity, "bounds": bnd, "integrator": "rk4",
        "measurement_delay": measurement_delay, "actuation_delay": actuation_delay,
    }
    bounds_arr = np.array([bnd["q_max"], bnd["dq_max"], bnd["tau_max"]])
    delays = (measurement_delay, actuation_delay)
    start = time.perf_counter()
    kernel = plant.kernel()
    if kernel is not None and not task_space:
        if progress is not None:
            progress(0, len(t))
        log, n_done, status, value = _run_compiled(kernel, controller, q0, dq0, ref, dt,
                                                   substeps, dist, noise_arr, vel_mode,
                                                   bounds_arr, n, delays, _plant_loop(plant))
        if progress is not None:
            progress(n_done, len(t))
        settings["loop"] = "fused"
    else:
        task_log = _task_log(controller, len(t)) if task_space else None
        engine = (None if task_space else
                  _mujoco_loop.engine_handles(plant, controller, dt, substeps))
        log, n_done, status, value = _run_stepping(plant, controller, q0, dq0, ref, dt,
                                                   substeps, disturbance, noise_arr, vel_mode,
                                                   bounds_arr, n, delays, task_log,
                                                   progress, engine)
        settings["loop"] = "python" if engine is None else "engine"
    wall = time.perf_counter() - start
    result = _make_result(grid, task_space, log, n_done, status, value, wall, settings,
                          RunInfo() if info is None else info)
    if task_space:
        result = _task_space_result(result, controller, ref, task_log)
    if throw and result.status != "ok":
        raise SimulationDiverged(result.message, result)
    return result


def _plant_loop(plant):
    """The fused loop for ``plant``: the plant's own (a ``NumbaPlant`` compiles one for its
    functions), or the built-in one that dispatches on the kernel's ``kind``."""
    return getattr(plant, "run_loop", _loop.run_loop)


def _run_compiled(kernel, controller, q0, dq0, ref, dt, substeps, dist, noise_arr, vel_mode,
                  bounds_arr, n, delays, run_loop=_loop.run_loop):
    kind, p = kernel
    model_kind, model_p = 0, np.zeros(1)
    if controller.model_based:
        model = controller.model
        if not controller.include_friction and hasattr(model, "without_friction"):
            model = model.without_friction()
        mk = model.kernel() if hasattr(model, "kernel") else None
        if mk is None:
            raise v.ParameterError(
                "simulate: ComputedTorque.model must have a compiled kernel to run on an "
                "analytic plant", owner="simulate", name="controller")
        model_kind, model_p = mk
    if dist is None:
        zeros = np.zeros((0, n))
        d = (zeros, zeros, zeros, np.zeros(0), zeros, zeros)
    else:
        d = (dist.amp, dist.omega, dist.phase, dist.step_time, dist.step_value, dist.table)
    # The loop writes every row of the samples it keeps: no NaN fill before it (a 15 s run's
    # log is 1.7 MB), only of the rows after an early stop.
    log = np.empty((_loop.N_LOG, ref.shape[0], n))
    status = np.zeros(3, dtype=np.int64)
    value = np.zeros(1)
    state = np.zeros_like(controller.state)
    n_done = run_loop(kind, p, q0, dq0, controller.icfg, controller.fcfg, controller.gains,
                      controller.M_bar, state, model_kind, model_p, ref, dt, substeps,
                      *d, noise_arr, vel_mode, bounds_arr, log, status, value, *delays)
    log[:, n_done:] = np.nan
    return log, n_done, status, value


def _run_stepping(plant, controller, q0, dq0, ref, dt, substeps, disturbance, noise_arr,
                  vel_mode, bounds_arr, n, delays, task_log=None, progress=None,
                  engine=None):
    """Engine plants, and controllers without a compiled kernel: the plant steps itself; the
    controller runs once per sample. ``task_log`` (task-space controllers) receives ``s`` and
    ``K_hat``, whose width is the task's, not the arm's. The delays act as in the compiled
    loop (``_loop.simulate_run``). With ``engine`` (a MuJoCo plant's handles) the same loop
    runs compiled, engine calls included (:mod:`._mujoco_loop`)."""
    meas_delay, act_delay = delays
    # A writable copy of the read-only memoised reference: Controller.step compiles for the
    # writable arrays a user passes, and a read-only row would be a second specialisation.
    ref = np.array(ref)
    seen = []  # the measurements (q, dq) of the last meas_delay + 1 samples
    commanded = []  # the torques of the last act_delay + 1 samples
    n_samples = ref.shape[0]
    log = np.full((_loop.N_LOG, n_samples, n), np.nan)
    status = np.zeros(3, dtype=np.int64)
    status[1:] = -1
    value = np.zeros(1)
    has_noise = noise_arr.shape[0] > 0
    dist_fn = table = None
    if disturbance is not None:
        # Sampled once on the grid of engine steps (sample k, substep j at index k S + j), so
        # that no disturbance object runs in Python inside the loop.
        h = dt / substeps
        n_sub = (n_samples - 1) * substeps + 1
        stage_times = (np.arange(2 * n_sub - 1) * (h / 2.0) if disturbance.needs_stage_grid
                       else np.zeros(0))
        table = disturbance.kernel_spec(n, stage_times).on_grid(
            np.arange(n_sub) * h, np.arange(n_sub) * 2)

        def dist_fn(tt, table=table, h=h):
            i = round(tt / h)
            if abs(tt - i * h) <= 1e-9 * h and 0 <= i < n_sub:
                return table[i]
            return disturbance.evaluate(tt, n)  # off the grid (e.g. inner RK stages)

    # The "true" h is what the engine computes, friction constraint included, when it can say.
    accel = getattr(plant, "engine_accel", plant.accel)
    plant.reset(q0, dq0)
    q, dq = np.array(q0, dtype=float), np.array(dq0, dtype=float)
    q_prev_clean = q.copy()
    controller.reset(q + (noise_arr[0] if has_noise else 0.0))
    if engine is not None:
        return _mujoco_loop.run(plant, controller, engine, q0, dq0, ref, dt, substeps, table,
                                noise_arr, vel_mode, bounds_arr, delays, dist_fn, progress,
                                PROGRESS_CHUNK)
    M_bar = controller.M_bar
    # An engine that keeps the acceleration its step starts from gives h for free (the same
    # evaluation the step integrates); otherwise the plant evaluates it once more per sample.
    engine_h = not controller.model_based and hasattr(plant, "start_accel")
    limit = plant.torque_limit
    neg_limit = None if limit is None else -limit
    bounds_q, bounds_dq, bounds_tau = bounds_arr
    for k in range(n_samples):
        if progress is not None and k % PROGRESS_CHUNK == 0:
            progress(k, n_samples)
        tk = k * dt
        q_meas = q + noise_arr[k] if has_noise else q.copy()
        if vel_mode == _loop.VEL_MEASURED:
            dq_meas = dq.copy()
        elif vel_mode == _loop.VEL_CLEAN_DIFFERENCE:
            dq_meas = (q - q_prev_clean) / dt
        else:
            dq_meas = None
        q_prev_clean = q
        if meas_delay:
            seen.append((q_meas, dq_meas))
            q_meas, dq_meas = seen[0]
            if len(seen) > meas_delay:
                del seen[0]
        tau = controller.step(tk, q_meas, dq_meas, ref[k])
        if act_delay:
            commanded.append(tau.copy())  # step() reuses its torque array
            tau = commanded.pop(0) if len(commanded) > act_delay else np.zeros(n)
        # np.clip's result, bit for bit, without its call overhead.
        tau = tau.copy() if limit is None else np.minimum(np.maximum(tau, neg_limit), limit)
        log[_loop.LOG_Q, k], log[_loop.LOG_DQ, k], log[_loop.LOG_TAU, k] = q, dq, tau
        log[_loop.LOG_H_HAT, k] = controller.h_hat
        if task_log is None:
            log[_loop.LOG_S, k] = controller.s
            log[_loop.LOG_K_HAT, k] = controller.K_hat
        else:
            task_log["s"][k] = controller.s
            task_log["K_hat"][k] = controller.K_hat
        last = k == n_samples - 1
        bad = _loop._first_violation(tau, bounds_tau)
        if not controller.model_based and (last or bad >= 0 or not engine_h):
            tau_d = None if dist_fn is None else dist_fn(tk)
            log[_loop.LOG_H, k] = tau - M_bar @ accel(tk, q, dq, tau, tau_d)
        if bad >= 0:
            status[:] = (_loop.TORQUE_BOUND, k, bad)
            value[0] = tau[bad]
            return log, k + 1, status, value
        if last:
            break
        # The sample's rows of the table when there is one (no Python call per engine step).
        dist_k = (table[k * substeps:(k + 1) * substeps]
                  if table is not None and plant.advance_takes_rows else dist_fn)
        q, dq = (np.array(x, dtype=float) for x in plant.advance(tk, tau, dt, substeps, dist_k))
        if engine_h:
            log[_loop.LOG_H, k] = tau - M_bar @ plant.start_accel
        bad = _loop._first_violation(q, np.inf)
        if bad < 0:
            bad = _loop._first_violation(dq, np.inf)
            if bad >= 0:
                bad += n
        if bad >= 0:
            status[:] = (_loop.NONFINITE_STATE, k + 1, bad % n)
            value[0] = q[bad] if bad < n else dq[bad - n]
            return log, k + 1, status, value
        for code, x, bound in ((_loop.POSITION_BOUND, q, bounds_q),
                               (_loop.VELOCITY_BOUND, dq, bounds_dq)):
            bad = _loop._first_violation(x, bound)
            if bad >= 0:
                status[:] = (code, k + 1, bad)
                value[0] = x[bad]
                return log, k + 1, status, value
    if progress is not None:
        progress(n_samples, n_samples)
    return log, n_samples, status, value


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


def _task_log(controller, n_samples: int) -> dict:
    """Buffers of the task-space signals, one column per task coordinate."""
    return {key: np.full((n_samples, controller.m), np.nan) for key in ("s", "K_hat")}


def _task_space_result(result: Result, controller, ref, task_log) -> Result:
    """A task-space run: the end-effector series and the task signals."""
    n_done = result.t.size
    return dataclasses.replace(
        result, s=task_log["s"][:n_done].copy(), K_hat=task_log["K_hat"][:n_done].copy(),
        x=controller.kinematics.positions(result.q), x_d=ref[:n_done, 0, :].copy())


def _make_result(grid: GridSamples, task_space: bool, log, n_done, status, value, wall,
                 settings, info) -> Result:
    keep = slice(0, n_done)
    q = log[_loop.LOG_Q, keep]
    res_status, message = "ok", ""
    code = int(status[0])
    if code != _loop.OK:
        res_status = "diverged"
        message = divergence_message(code, int(status[1]), int(status[2]), float(value[0]),
                                     n_done, grid.t)
    if task_space:
        # A task-space run has no joint reference: its q_d, dq_d and error are NaN.
        q_d, dq_d, error = (np.full(q.shape, np.nan) for _ in range(3))
    else:
        # Views of the memoised grid (read-only, shared by the runs on it), not copies.
        q_d, dq_d = grid.q_d[keep], grid.dq_d[keep]
        error = q_d - q
    # The logged signals are the log's own rows (contiguous views of an array this run made
    # and nobody else holds), not copies: a copy of every row cost 1 ms per 15 s run.
    return Result(
        t=grid.t[keep], q=q, dq=log[_loop.LOG_DQ, keep], q_d=q_d, dq_d=dq_d, error=error,
        tau=log[_loop.LOG_TAU, keep], h=log[_loop.LOG_H, keep],
        h_hat=log[_loop.LOG_H_HAT, keep], K_hat=log[_loop.LOG_K_HAT, keep],
        s=log[_loop.LOG_S, keep], status=res_status, message=message, wall_time=wall,
        settings=settings, info=info)
