"""The compiled closed loop of a MuJoCo plant: controller and engine steps in one call.

The stepping loop of :func:`tdcontrol.simulation.closed_loop.simulate` calls the controller
kernel, about forty small numpy operations and the engine once per sample from Python; with the
Euler integrator that Python costs as much as the engine. :func:`run_engine_loop` does the same
work in one compiled call: it calls the controller's kernel
(:func:`~tdcontrol.controllers.kernels.step_packed`, the one :meth:`Controller.step` calls),
and the engine's C functions (:mod:`tdcontrol.plants.mujoco_engine`) on the plant's own
``mjData``, in the order :meth:`MujocoPlant.advance` calls them:

* per sample: measure (noise, velocity source, measurement delay), the controller, the
  actuation delay, clip to the torque limit, log;
* per engine step ``j`` at ``t_j = t + j dt / S``: ``qfrc_applied = tau - tau_d(t_j)`` (a row
  of the disturbance table), the model with or without the payload by ``t_j``; the first step
  is ``mj_forward``, the acceleration kept for ``h``, then the integrator's update (what
  ``mj_step`` does), the others ``mj_step``.
* with plant effects (:mod:`.effects`): the encoder rounds the measured position, and each
  engine step applies ``qfrc_applied = u - tau_d(t_j)``, ``u`` the torque the effects let
  through from the step's start state (:func:`.effects.engine_terms`, which moves the LuGre
  bristles and the actuator torque over the step); without them none of this runs.

Every floating-point operation is the stepping loop's, in the same order, so both give the same
bits (the tests compare them). What the compiled loop leaves to Python: ``h = tau - M_bar ddq``
(numpy's product, after the run) and the last sample's ``h`` (the engine's acceleration on
scratch data, as the stepping loop evaluates it), and raising a controller's error (by
repeating its refused step, which left the controller unchanged).

The loop releases the GIL, as the bindings do around ``mj_step``: runs on separate plants and
controllers can share a process's threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..controllers import kernels as CK
from ..controllers import laws as LW
from ..plants import mujoco_engine as MC
from . import _loop
from . import effects as FX
from . import sampled as SP

__all__ = ["run_engine_loop", "REFUSED"]

#: ``status[0]`` when the controller refused a sample (the caller raises its error).
REFUSED = 100


@njit(cache=True, nogil=True)
def run_engine_loop(forward, step, euler, runge_kutta, implicit, integrator, m_free, m_loaded,
                    data, payload_time, qpos, qvel, qacc, qfrc, ibuf, fbuf, q0, dq0, ref, dt,
                    substeps, table, noise, vel_mode, limit, bounds, meas_delay, act_delay, log,
                    accel, seen, status, value, eflags, eff, fx_state, k_start, k_stop):
    """Run samples ``k_start`` to ``k_stop - 1`` of the sampled-data loop of a MuJoCo plant;
    return the number of samples logged so far (``k_stop`` if the run goes on).

    Args:
        forward, step, euler, runge_kutta, implicit: the engine's C functions
            (:class:`~tdcontrol.plants.mujoco_engine.EngineLibrary`).
        integrator: what the first engine step of a sample does after ``mj_forward``
            (``mujoco_engine.EULER``, ``RUNGE_KUTTA`` or ``IMPLICIT``).
        m_free, m_loaded, data: ``mjModel*`` without and with the payload, ``mjData*``.
        payload_time: [s] from when ``m_loaded`` is stepped (``inf``: never).
        qpos, qvel, qacc, qfrc: views of the data's arrays, shape (n,).
        ibuf, fbuf: the controller's packed buffers (:class:`Controller`), already reset.
        q0, dq0: the state the data holds at ``t = 0`` [rad], [rad/s].
        ref: the reference, shape (N + 1, 3, n). dt: sample period [s]. substeps: engine
            steps per sample.
        table: ``tau_d`` [N m] at every engine step ``k S + j``, shape (N S + 1, n), or (0, n).
        noise: measurement noise [rad], shape (N + 1, n), or (0, n).
        vel_mode: ``_loop.VEL_*``. limit: torque limit [N m], shape (n,), or (0,) for none.
        bounds: ``(q_max, dq_max, tau_max)``. meas_delay, act_delay: [samples].
        log: ``(_loop.N_LOG, N + 1, n)``, NaN-filled; rows Q, DQ, TAU, H_HAT, K_HAT, S
            filled here (H by the caller from ``accel``).
        accel: out, the engine's acceleration at the start of every sample that was advanced
            [rad/s^2], shape (N + 1, n).
        seen: scratch, shape (2 (meas_delay + 1) + act_delay + 1 + 8, n).
        status: out, ``(code, sample, joint)``: ``_loop`` status codes, or
            ``(REFUSED, sample, the controller's return code)`` with the refused measurement
            left in ``seen[-2]`` (position) and ``seen[-1]`` (velocity). value: out, the
            offending value.
        eflags, eff: the plant effects (:mod:`.effects`), the ``FX_*`` word and the
            ``(N_EFF, n)`` parameters; ``eflags = 0``: none, the loop of a run without them.
        fx_state: the effects' states, shape (3, n): rows ``FX_Z``, ``FX_TA``
            (:func:`.effects.engine_terms`, zero at ``t = 0``) and a scratch row.
        k_start, k_stop: the samples to run; a run in pieces (for a progress display) resumes
            from ``seen``, ``fx_state`` and the data, which hold the whole state between the
            pieces.
    """
    n = q0.shape[0]
    n_samples = ref.shape[0]
    h = dt / substeps
    rows_m = meas_delay + 1
    rows_a = act_delay + 1
    # Rows of ``seen``: the delay lines of the measured q and dq (meas_delay + 1 rows each) and
    # of the commanded torque (act_delay + 1), then the state, the previous clean position,
    # this sample's measurement, the torque held, and the measurement handed to the
    # controller (the last two rows, which the caller reads after a refusal).
    q_line = seen[0:rows_m]
    dq_line = seen[rows_m:2 * rows_m]
    tau_line = seen[2 * rows_m:2 * rows_m + rows_a]
    o_q = 2 * rows_m + rows_a
    q = seen[o_q]
    dq = seen[o_q + 1]
    q_prev = seen[o_q + 2]
    q_meas = seen[o_q + 3]
    dq_meas = seen[o_q + 4]
    tau = seen[o_q + 5]
    q_use = seen[o_q + 6]
    dq_use = seen[o_q + 7]
    if k_start == 0:
        for i in range(n):
            q[i] = q0[i]
            dq[i] = dq0[i]
            q_prev[i] = q0[i]
    o_out = ibuf[CK.IB_OUT]
    use_dq = vel_mode != SP.VEL_DIFFERENCE
    for k in range(k_start, k_stop):
        SP.measure(q, dq, q_prev, noise, k, vel_mode, dt, q_meas, dq_meas)
        if eflags & FX.FX_ENCODER:
            FX.quantise(q_meas, eff)
        SP.delay(q_line, k, q_meas, q_use, False)
        SP.delay(dq_line, k, dq_meas, dq_use, False)
        code = CK.step_packed(ibuf, fbuf, q_use, dq_use, use_dq, ref[k])
        if code != CK.STEP_OK and code != CK.STEP_HELD:
            status[0], status[1], status[2] = REFUSED, k, code
            return k
        _actuate(fbuf, o_out, tau_line, k, act_delay, limit, tau)
        for i in range(n):
            SP.log_row(log, k, i, q[i], dq[i], tau[i], fbuf[o_out + n + i],
                       fbuf[o_out + 2 * n + i], fbuf[o_out + 3 * n + i], np.nan)
        bad = SP.first_violation(tau, bounds[2])
        if bad >= 0:
            status[0], status[1], status[2] = _loop.TORQUE_BOUND, k, bad
            value[0] = tau[bad]
            return k + 1
        if k == n_samples - 1:
            break
        _engine_sample(forward, step, euler, runge_kutta, implicit, integrator, m_free,
                       m_loaded, data, payload_time, qfrc, qacc, tau, table, k, k * dt, h,
                       substeps, accel, eflags, eff, fx_state, qpos, qvel)
        for i in range(n):
            q[i] = qpos[i]
            dq[i] = qvel[i]
        if SP.check_state(q, dq, bounds[0], bounds[1], k + 1, status, value):
            return k + 1
    return k_stop


@njit(cache=True, nogil=True, inline="always")
def _actuate(fbuf, o_out, tau_line, k, act_delay, limit, tau):
    """The torque the plant receives at sample ``k``: the controller's (``fbuf[o_out:]``)
    pushed into the actuation delay line, the one commanded ``act_delay`` samples ago (zero
    before the first one arrives), within the actuator's ``limit`` [N m] (none when empty;
    NaN kept), into ``tau``."""
    n = tau.shape[0]
    for i in range(n):
        tau[i] = fbuf[o_out + i]
    SP.delay(tau_line, k, tau, tau, True)
    if limit.shape[0] > 0:
        for i in range(n):
            tau[i] = LW.clamp(tau[i], limit[i])


@njit(cache=True, nogil=True, inline="always")
def _engine_sample(forward, step, euler, runge_kutta, implicit, integrator, m_free, m_loaded,
                   data, payload_time, qfrc, qacc, tau, table, k, tk, h, substeps, accel,
                   eflags, eff, fx_state, qpos, qvel):
    """The engine steps of sample ``k`` (from ``tk`` [s], steps of ``h``), ``tau`` [N m]
    held: ``qfrc_applied = tau - tau_d(t_j)`` per step; the first is ``mj_forward`` (its
    acceleration kept in ``accel[k]``) and the integrator's update, the others ``mj_step``.
    With plant effects (``eflags``) the torque of each step is the effects' ``u`` from the
    step's start state (:func:`.effects.engine_terms`, which also moves their states over the
    step), ``qfrc_applied = u - tau_d(t_j)``."""
    has_table = table.shape[0] > 0
    u = fx_state[2]
    for j in range(substeps):
        tj = tk + j * h
        m = m_loaded if tj >= payload_time else m_free
        if eflags != 0:
            FX.engine_terms(eflags, eff, h, qpos, qvel, tau, fx_state, u, True)
            for i in range(tau.shape[0]):
                qfrc[i] = u[i] - table[k * substeps + j, i] if has_table else u[i]
        else:
            for i in range(tau.shape[0]):
                qfrc[i] = tau[i] - table[k * substeps + j, i] if has_table else tau[i]
        if j == 0:
            forward(m, data)
            for i in range(tau.shape[0]):
                accel[k, i] = qacc[i]
            if integrator == MC.RUNGE_KUTTA:
                runge_kutta(m, data, 4)
            elif integrator == MC.EULER:
                euler(m, data)
            else:
                implicit(m, data)
        else:
            step(m, data)


def _plain(x) -> np.ndarray:
    """``x`` as a C-contiguous, aligned, writeable float64 array (a copy only if it is not)."""
    return np.require(x, dtype=np.float64, requirements=("C", "A", "W"))


#: Compiled entry points of :func:`run_engine_loop` by the layout of the call's arrays.
_ENTRIES: dict = {}


def _entry(args):
    """The compiled :func:`run_engine_loop` for ``args``, called directly from the second run
    on: numba's dispatcher types all 38 arguments at every call, 0.4 ms (mostly the five
    ctypes functions), a tenth of a 0.1 s run. The key is what numba's array types are made of
    (dtype, dimensions, contiguity, alignment, writeability); the ctypes functions' types are
    fixed by :mod:`~tdcontrol.plants.mujoco_engine` and the scalars are Python floats and ints."""
    key = tuple((a.dtype.char, a.ndim, a.flags.c_contiguous, a.flags.aligned, a.flags.writeable)
                for a in args if isinstance(a, np.ndarray))
    found = _ENTRIES.get(key)
    if found is not None:
        return found
    overloads = getattr(run_engine_loop, "overloads", None)
    if overloads is None:  # NUMBA_DISABLE_JIT: a plain Python function
        return run_engine_loop
    signature = tuple(run_engine_loop.typeof_pyval(a) for a in args)
    run_engine_loop.compile(signature)
    _ENTRIES[key] = found = overloads[signature].entry_point
    return found


def engine_handles(plant, controller, dt: float, substeps: int):
    """The plant's :class:`~tdcontrol.plants.mujoco_engine.EngineHandles` when the compiled loop
    covers the run, else None (the stepping loop runs it): a plant that offers them (MuJoCo
    with its engine library reachable, engine steps of ``dt / substeps``) and a model-free
    controller with a compiled kernel."""
    offer = getattr(plant, "engine_handles", None)
    if offer is None or controller.model_based or not controller.has_kernel:
        return None
    return offer(dt, substeps)


def run(plant, controller, handles, q0, dq0, ref, dt, substeps, table, noise_arr, vel_mode,
        bounds_arr, delays, dist_fn, progress=None, chunk=100, effects=(0, None)):
    """:func:`run_engine_loop` for ``simulate``, with the stepping loop's inputs and outputs:
    the plant and the controller are reset, ``table`` holds ``tau_d`` at every engine step (or
    is None) and ``dist_fn(t)`` returns its row at a sample time. With ``progress`` the loop
    runs in pieces of ``chunk`` samples and ``progress(done, total)`` is called before each
    piece and at the end, as the stepping loop calls it; otherwise in one call.
    ``effects``: the plant effects' ``(flags, eff)`` (:func:`.effects.effects_kernel`);
    ``(0, ...)`` for none (the controller was reset on the measurement they give).

    Returns:
        ``(log, n_done, status, value)`` as the stepping loop returns them.

    Raises:
        MeasurementError, ParameterError: what :meth:`Controller.step` raises for a sample it
            refused (``on_bad_measurement="raise"``).
    """
    n = controller.n
    n_samples = ref.shape[0]
    meas_delay, act_delay = delays
    log = np.full((_loop.N_LOG, n_samples, n), np.nan)
    accel = np.full((n_samples, n), np.nan)
    seen = np.zeros((2 * (meas_delay + 1) + act_delay + 1 + 8, n))
    status = np.zeros(3, dtype=np.int64)
    status[1:] = -1
    value = np.zeros(1)
    lib = handles.lib
    rows = np.zeros((0, n)) if table is None else table
    eflags, eff = int(effects[0]), effects[1]
    eff = np.zeros((FX.N_EFF, n)) if eff is None else _plain(eff)
    fx_state = np.zeros((FX.FX_STATE_ROWS + 1, n))
    args = (lib.forward, lib.step, lib.euler, lib.runge_kutta, lib.implicit,
            int(handles.integrator), int(handles.model_free), int(handles.model_loaded),
            int(handles.data), float(handles.payload_time), handles.qpos, handles.qvel,
            handles.qacc, handles.qfrc_applied, controller._ibuf, controller._fbuf,
            _plain(q0), _plain(dq0), _plain(ref), float(dt), int(substeps), _plain(rows),
            _plain(noise_arr), int(vel_mode), _plain(handles.torque_limit), _plain(bounds_arr),
            int(meas_delay), int(act_delay), log, accel, seen, status, value, eflags, eff,
            fx_state)
    entry = _entry(args + (0, n_samples))
    if progress is None:
        n_done = entry(*args, 0, n_samples)
    else:
        n_done = 0
        while n_done < n_samples and int(status[0]) == _loop.OK:
            progress(n_done, n_samples)
            n_done = entry(*args, n_done, min(n_done + chunk, n_samples))
        if int(status[0]) == _loop.OK:
            progress(n_samples, n_samples)
    code = int(status[0])
    if code == REFUSED:
        k = int(status[1])
        dq_meas = seen[-1].copy() if vel_mode != _loop.VEL_DIFFERENCE else None
        controller.step(k * dt, seen[-2].copy(), dq_meas, ref[k])  # raises
        raise AssertionError("the controller accepted a sample it had refused")
    # The samples the engine advanced: the sample after the last one was reached by it.
    advanced = n_done if code in (_loop.NONFINITE_STATE, _loop.POSITION_BOUND,
                                  _loop.VELOCITY_BOUND) else n_done - 1
    if advanced > 0:
        # h = tau - M_bar ddq with numpy's product per sample, as the stepping loop has it.
        M_bar = controller.M_bar
        tau = log[_loop.LOG_TAU, :advanced]
        log[_loop.LOG_H, :advanced] = tau - np.matmul(M_bar, accel[:advanced, :, None])[:, :, 0]
        last = advanced - 1
        plant.engine_advanced(last * dt + dt, tau[last], accel[last])
    if advanced < n_done:
        # The last sample logged (the run's end, or a torque out of bounds) was not advanced:
        # its h from the engine's acceleration on scratch data, as the stepping loop does.
        k = n_done - 1
        tk = k * dt
        tau_k = log[_loop.LOG_TAU, k]
        tau_d = None if dist_fn is None else dist_fn(tk)
        q_k, dq_k = log[_loop.LOG_Q, k], log[_loop.LOG_DQ, k]
        if eflags:
            # the torque the effects would let through in the next engine step (as a step of
            # this sample would have begun), without moving their states
            u = np.zeros(n)
            FX.engine_terms(eflags, eff, float(dt / substeps), q_k, dq_k, tau_k, fx_state, u,
                            False)
            ddq = plant.engine_accel(tk, q_k, dq_k, tau_k, tau_d, applied=u)
        else:
            ddq = plant.engine_accel(tk, q_k, dq_k, tau_k, tau_d)
        log[_loop.LOG_H, k] = tau_k - controller.M_bar @ ddq
    return log, n_done, status, value


@njit(cache=True)
def replay_engine(step, model, data, qpos, qvel, qfrc, path, applied, substeps):
    """The engine alone along a logged path, without Python (the benchmark's floor): for each
    sample ``k`` put the data at ``path[0, k]``, ``path[1, k]`` [rad], [rad/s], apply
    ``applied[k]`` [N m] and take ``substeps`` steps (``mj_step``)."""
    for k in range(applied.shape[0]):
        for i in range(qpos.shape[0]):
            qpos[i] = path[0, k, i]
            qvel[i] = path[1, k, i]
            qfrc[i] = applied[k, i]
        for _ in range(substeps):
            step(model, data)
