"""``simulate()``: sampled-data closed-loop simulation of one run.

:func:`simulate` prepares the run (:func:`._prepare.prepare_run`, shared with
``simulate_batch``), dispatches it to the fused compiled loop (:func:`_run_compiled`) or the
stepping loop (:func:`_run_stepping`: engine plants, and controllers without a compiled kernel)
and builds the :class:`Result`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from ..controllers.base import Controller
from ..controllers.kernels import paper_step
from ..errors import SimulationDiverged
from ..plants.base import Plant
from ..signals import Disturbance, MeasurementNoise
from ..trajectories import GridSamples, Trajectory
from . import _compile_ahead, _compile_notice, _loop, mujoco_loop
from ._prepare import DEFAULT_BOUNDS, VELOCITY_SOURCES, PreparedRun, prepare_run
from ._prepare import DELAY_NAMES as DELAY_NAMES
from ._prepare import check_delay as check_delay
from ._prepare import velocity_mode as velocity_mode
from .effects import EngineEffects, PlantEffects
from .result import Result, RunInfo
from .status import divergence_message

__all__ = ["simulate", "VELOCITY_SOURCES", "DEFAULT_BOUNDS"]

#: ``simulate`` keeps no window metrics (``run_loop``'s ``wbounds``).
_NO_WINDOWS = np.zeros((0, 2))
#: The loop's specialisations (``(sine_path, general)`` of its path) whose first run this
#: process checked for a cold cache (:mod:`._compile_ahead`), so that later runs skip it.
_AHEAD_TRIED: set = set()

#: Samples between two calls of ``simulate``'s ``progress`` on the stepping path: at 1 kHz a
#: tenth of a simulated second, a few per wall-clock second of a MuJoCo run.
PROGRESS_CHUNK = 100


def simulate(plant: Plant, controller: Controller, trajectory: Trajectory, *, duration: float,
             dt: float | None = None, substeps: int = 10, q0=None, dq0=None,
             disturbance: Disturbance | None = None, noise: MeasurementNoise | None = None,
             seed: int | None = 0, velocity: str = "difference", bounds: dict | None = None,
             measurement_delay: int = 0, actuation_delay: int = 0,
             throw: bool = False, info: RunInfo | None = None,
             progress: Callable[[int, int], None] | None = None,
             effects: PlantEffects | None = None) -> Result:
    """Run ``controller`` on ``plant`` along ``trajectory`` for ``duration`` seconds.

    The controller runs every ``dt`` on the measured position (plus ``noise``) and its torque is
    held (zero-order hold) while the plant integrates with ``substeps`` fixed RK4 steps per
    sample, the disturbance evaluated at every RK4 stage. Analytic plants run in one fused
    compiled loop; engine plants (MuJoCo) step in their engine, the controller kernel called
    once per sample: for a MuJoCo plant and a model-free controller in one compiled call as
    well (:mod:`.mujoco_loop`, the same bits), otherwise from Python.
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
        effects: plant effects (:class:`~tdcontrol.simulation.effects.PlantEffects`: Stribeck
            and LuGre friction, encoder quantisation, actuator lag, torque ripple), or None.
            They run on the fused loop (TwoLinkArm, NumbaPlant) and on MuJoCo plants (per
            engine step, any controller; docs/plant-effects.md); plants written in Python and
            task-space controllers on an analytic plant refuse them (ParameterError). None, or
            all off: the numbers of a run without them, bit for bit.

    Returns:
        A :class:`Result`.
    """
    run = prepare_run(plant, controller, trajectory, duration=duration, dt=dt, substeps=substeps,
                      q0=q0, dq0=dq0, disturbance=disturbance, noise=noise, seed=seed,
                      velocity=velocity, bounds=bounds, measurement_delay=measurement_delay,
                      actuation_delay=actuation_delay, throw=throw, progress=progress,
                      effects=effects)
    start = time.perf_counter()
    out, loop, task_log = _dispatch(run, progress)
    wall = time.perf_counter() - start
    return _build_result(run, out, loop, task_log, wall, info)


def _dispatch(run: PreparedRun, progress):
    """Run ``run`` on its loop; returns ``((log, n_done, status, value), loop, task_log)``,
    ``loop`` as ``Result.settings["loop"]`` names it."""
    n_samples = run.grid.t.shape[0]
    if run.fused:
        if progress is not None:
            progress(0, n_samples)
        out = _run_compiled(run)
        if progress is not None:
            progress(out[1], n_samples)
        return out, "fused", None
    task_log = _task_log(run.controller, n_samples) if run.task_space else None
    engine = (None if run.task_space else mujoco_loop.engine_handles(
        run.plant, run.controller, run.common.dt, run.common.substeps))
    if engine is not None:
        _compile_notice.before_call(mujoco_loop.run_engine_loop)
    out = _run_stepping(run, task_log, progress, engine)
    return out, "python" if engine is None else "engine", task_log


def _build_result(run: PreparedRun, out, loop: str, task_log, wall: float, info) -> Result:
    """The :class:`Result` of a run the loop returned ``out`` for; raises
    :class:`SimulationDiverged` for a diverged run with ``throw``."""
    log, n_done, status, value = out
    result = _make_result(run.grid, run.task_space, log, n_done, status, value, wall,
                          {**run.settings, "loop": loop}, RunInfo() if info is None else info)
    if run.task_space:
        result = _task_space_result(result, run.controller, run.grid.ref, task_log)
    if run.throw and result.status != "ok":
        raise SimulationDiverged(result.message, result)
    return result


def _run_compiled(run: PreparedRun):
    """The fused compiled loop: plant, controller and disturbance in one call."""
    c, controller = run.common, run.controller
    n, ref, dist = c.n, run.grid.ref, run.dist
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
    kind, p = run.kernel
    model_kind, model_p = run.model
    path = _loop.plant_path(kind, n, run.effects[0], d[0], d[1], d[2], d[3], d[5],
                            paper_step=paper_step(controller.icfg, controller.gains),
                            delays=c.delays)
    # No metric accumulators (the log has every sample): None on the paper's plant path, which
    # then compiles none; empty arrays on the others, whose one specialisation the batches
    # share.
    no_metrics = (None, None) if path[0] else (np.zeros((0, n)), np.zeros((0, 2, n)))
    args = (kind, p, run.q0, run.dq0, controller.icfg, controller.fcfg, controller.gains,
            controller.M_bar, state, model_kind, model_p, ref, c.dt, c.substeps, *d,
            run.noise_arr, c.vel_mode, c.bounds_arr, log, status, value, _NO_WINDOWS,
            *no_metrics, *path, *c.delays, *run.effects)
    # The notice per specialisation: the paper's plant path may be cached and this one not.
    key = "simulate_run_fx" if path[0] else "simulate_run_fx_other_paths"
    seconds = _compile_notice.SECONDS[key]
    _compile_notice.before_call(_loop.run_loop, seconds=seconds, args=args)
    if (path[0], path[4]) not in _AHEAD_TRIED:  # once per process and specialisation: cold?
        _AHEAD_TRIED.add((path[0], path[4]))
        if _compile_notice.is_cold(_loop.run_loop, args):
            _compile_ahead.compile_ahead(args)
    n_done = _loop.run_loop(*args)
    log[:, n_done:] = np.nan
    return log, n_done, status, value


def _run_stepping(run: PreparedRun, task_log=None, progress=None, engine=None):
    """Engine plants, and controllers without a compiled kernel: the plant steps itself; the
    controller runs once per sample. ``task_log`` (task-space controllers) receives ``s`` and
    ``K_hat``, whose width is the task's, not the arm's. The delays act as in the compiled
    loop (``_loop.simulate_run_fx``). With ``engine`` (a MuJoCo plant's handles) the same loop
    runs compiled, engine calls included (:mod:`.mujoco_loop`)."""
    c, plant, controller = run.common, run.plant, run.controller
    # A writable copy of the read-only memoised reference: Controller.step compiles for the
    # writable arrays a user passes, and a read-only row would be a second specialisation.
    ref = np.array(run.grid.ref)
    table, dist_fn = _stepping_disturbance(run.disturbance, c.n, c.steps, c.dt, c.substeps)
    plant.reset(run.q0, run.dq0)
    q, dq = np.array(run.q0, dtype=float), np.array(run.dq0, dtype=float)
    noise_arr = run.noise_arr
    seen0 = q + (noise_arr[0] if noise_arr.shape[0] > 0 else 0.0)
    # Plant effects on an engine plant (_prepare.check_effects_loop admitted them): applied per
    # engine step, the encoder rounding what the controller sees from its reset on.
    fx = EngineEffects(*run.effects) if run.effects[0] else None
    if fx is not None:
        fx.quantise(seen0)
    controller.reset(seen0)
    if engine is not None:
        return mujoco_loop.run(plant, controller, engine, run.q0, run.dq0, ref, c.dt,
                                c.substeps, table, noise_arr, c.vel_mode, c.bounds_arr,
                                c.delays, dist_fn, progress, PROGRESS_CHUNK, run.effects)
    return _step_samples(run, ref, q, dq, table, dist_fn, task_log, progress, fx)


def _stepping_disturbance(disturbance, n, steps, dt, substeps):
    """``(table, dist_fn)`` of the stepping loop, ``(None, None)`` without a disturbance.

    The disturbance is sampled once on the grid of engine steps (sample k, substep j at index
    k S + j), so that no disturbance object runs in Python inside the loop; ``dist_fn(t)``
    returns its row there, and evaluates the disturbance off the grid (inner RK stages)."""
    if disturbance is None:
        return None, None
    h = dt / substeps
    n_sub = steps * substeps + 1
    stage_times = (np.arange(2 * n_sub - 1) * (h / 2.0) if disturbance.needs_stage_grid
                   else np.zeros(0))
    table = disturbance.kernel_spec(n, stage_times).on_grid(
        np.arange(n_sub) * h, np.arange(n_sub) * 2)

    def dist_fn(tt, table=table, h=h):
        i = round(tt / h)
        if abs(tt - i * h) <= 1e-9 * h and 0 <= i < n_sub:
            return table[i]
        return disturbance.evaluate(tt, n)

    return table, dist_fn


def _step_samples(run: PreparedRun, ref, q, dq, table, dist_fn, task_log, progress, fx=None):
    """The stepping loop proper, sample by sample from the reset plant at ``(q, dq)``;
    returns ``(log, n_done, status, value)`` as the compiled loop fills them. ``fx``: the
    plant effects (:class:`.effects.EngineEffects`) of a plant that applies them per engine
    step (``plant.advance(..., effects=fx)``), or None."""
    c, plant, controller = run.common, run.plant, run.controller
    n, dt, substeps, n_samples = c.n, c.dt, c.substeps, ref.shape[0]
    meas_delay, act_delay = c.delays
    seen, commanded = [], []  # the last meas_delay + 1 measurements, act_delay + 1 torques
    log = np.full((_loop.N_LOG, n_samples, n), np.nan)
    status = np.zeros(3, dtype=np.int64)
    status[1:] = -1
    value = np.zeros(1)
    noise_arr, vel_mode = run.noise_arr, c.vel_mode
    has_noise = noise_arr.shape[0] > 0
    # The "true" h is what the engine computes, friction constraint included, when it can say.
    accel = getattr(plant, "engine_accel", plant.accel)
    M_bar = controller.M_bar
    # An engine that keeps the acceleration its step starts from gives h for free (the same
    # evaluation the step integrates); otherwise the plant evaluates it once more per sample.
    engine_h = not controller.model_based and hasattr(plant, "start_accel")
    limit = plant.torque_limit
    neg_limit = None if limit is None else -limit
    bounds_q, bounds_dq, bounds_tau = c.bounds_arr
    q_prev_clean = q.copy()
    # the engine's step, for the effects' torque at a sample's start (the h logged)
    fx_h = None if fx is None else plant.engine_step(dt, substeps)
    for k in range(n_samples):
        if progress is not None and k % PROGRESS_CHUNK == 0:
            progress(k, n_samples)
        tk = k * dt
        q_meas = q + noise_arr[k] if has_noise else q.copy()
        if fx is not None:
            fx.quantise(q_meas)
        dq_meas = _velocity_measurement(vel_mode, q, dq, q_prev_clean, dt)
        q_prev_clean = q
        if meas_delay:
            q_meas, dq_meas = _delayed(seen, meas_delay, (q_meas, dq_meas))
        tau = controller.step(tk, q_meas, dq_meas, ref[k])
        if act_delay:
            commanded.append(tau.copy())  # step() reuses its torque array
            tau = commanded.pop(0) if len(commanded) > act_delay else np.zeros(n)
        # np.clip's result, bit for bit, without its call overhead.
        tau = tau.copy() if limit is None else np.minimum(np.maximum(tau, neg_limit), limit)
        _log_sample(log, task_log, k, q, dq, tau, controller)
        last = k == n_samples - 1
        bad = _loop._first_violation(tau, bounds_tau)
        if not controller.model_based and (last or bad >= 0 or not engine_h):
            tau_d = None if dist_fn is None else dist_fn(tk)
            if fx is None:
                log[_loop.LOG_H, k] = tau - M_bar @ accel(tk, q, dq, tau, tau_d)
            else:
                log[_loop.LOG_H, k] = tau - M_bar @ accel(
                    tk, q, dq, tau, tau_d, applied=fx.torque(q, dq, tau, fx_h))
        if bad >= 0:
            return _stopped(log, status, value, k + 1, (_loop.TORQUE_BOUND, k, bad), tau[bad])
        if last:
            break
        # The sample's rows of the table when there is one (no Python call per engine step).
        dist_k = (table[k * substeps:(k + 1) * substeps]
                  if table is not None and plant.advance_takes_rows else dist_fn)
        moved = (plant.advance(tk, tau, dt, substeps, dist_k) if fx is None else
                 plant.advance(tk, tau, dt, substeps, dist_k, effects=fx))
        q, dq = (np.array(x, dtype=float) for x in moved)
        if engine_h:
            log[_loop.LOG_H, k] = tau - M_bar @ plant.start_accel
        stop = _state_violation(q, dq, bounds_q, bounds_dq)
        if stop is not None:
            return _stopped(log, status, value, k + 1, (stop[0], k + 1, stop[1]), stop[2])
    if progress is not None:
        progress(n_samples, n_samples)
    return log, n_samples, status, value


def _delayed(seen: list, delay: int, measurement):
    """The measurement of ``delay`` samples before, or the first one before that: ``seen``
    holds the last ``delay`` (+ 1 while this one is read) of them."""
    seen.append(measurement)
    out = seen[0]
    if len(seen) > delay:
        del seen[0]
    return out


def _velocity_measurement(vel_mode, q, dq, q_prev_clean, dt):
    """The velocity the controller is given (None: it differentiates its measurement)."""
    if vel_mode == _loop.VEL_MEASURED:
        return dq.copy()
    if vel_mode == _loop.VEL_CLEAN_DIFFERENCE:
        return (q - q_prev_clean) / dt
    return None


def _log_sample(log, task_log, k, q, dq, tau, controller):
    """Sample ``k``'s row of every signal; ``s`` and ``K_hat`` into ``task_log`` if any."""
    log[_loop.LOG_Q, k], log[_loop.LOG_DQ, k], log[_loop.LOG_TAU, k] = q, dq, tau
    log[_loop.LOG_H_HAT, k] = controller.h_hat
    if task_log is None:
        log[_loop.LOG_S, k] = controller.s
        log[_loop.LOG_K_HAT, k] = controller.K_hat
    else:
        task_log["s"][k] = controller.s
        task_log["K_hat"][k] = controller.K_hat


def _state_violation(q, dq, bounds_q, bounds_dq):
    """``(code, joint, value)`` of the first joint whose state is not finite, else of the first
    entry beyond its bound; None when the state is fine (the compiled loops'
    ``sampled.check_state``, in its order)."""
    finite = np.isfinite(q) & np.isfinite(dq)
    if not finite.all():
        i = int(np.argmin(finite))
        return _loop.NONFINITE_STATE, i, q[i] if not np.isfinite(q[i]) else dq[i]
    for code, x, bound in ((_loop.POSITION_BOUND, q, bounds_q),
                           (_loop.VELOCITY_BOUND, dq, bounds_dq)):
        bad = _loop._first_violation(x, bound)
        if bad >= 0:
            return code, bad, x[bad]
    return None


def _stopped(log, status, value, n_done, where, x):
    """The stepping loop's return for a run stopped at ``where = (code, sample, joint)`` by
    the value ``x``, with its ``n_done`` samples logged."""
    status[:] = where
    value[0] = x
    return log, n_done, status, value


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
