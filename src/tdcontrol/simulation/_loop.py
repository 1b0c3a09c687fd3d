"""The fused compiled simulation loop: sampled-data control of an analytic plant.

One call runs a whole simulation without returning to Python: every ``dt`` the controller
kernel reads the (noisy) measurement and produces a torque that is held constant (zero-order
hold) while the plant integrates with ``substeps`` fixed RK4 steps. The disturbance is evaluated
at every RK4 stage. Failures are status codes, never exceptions (the caller turns them into a
``Result.status``).

:func:`simulate_run_fx` is the one body of that loop: ``simulate`` calls it (as
:data:`run_loop`) and the parallel batch kernel of :mod:`tdcontrol.simulation.batch` calls it
for each run, so a batch run is the serial run.
Besides the full log it can accumulate the per-run metrics of :func:`tdcontrol.metrics.summary`
sample by sample, so a batch keeps memory flat in the length of the runs (``simulate`` keeps
the log instead, and on the paper's path passes no accumulators, so none is compiled there).

Why the code is shaped as it is (see ``benchmarks/RESULTS.md`` for the measurements):

* numba passes arrays to a function that it does not inline with an atomic reference-count
  update per array; in a loop that evaluates the plant 40 times per sample this cost more
  than the dynamics. The two-link arm therefore has a scalar path (state in local variables,
  :func:`~tdcontrol.plants.kernels.two_link_accel`), and any other plant the generic array
  path; both perform the same floating-point operations in the same order.
* A sinusoid that is the same on several joints is evaluated once per stage (same argument,
  same bits).
* The paper's runs compile only what they run (:func:`plant_path`): the path arrives as
  five arguments, the paper's ``(True, None, None, None, None)``, and numba drops every
  branch on a ``None`` argument before it types the loop; another law or a delay on the
  paper's arm passes ``general=True`` on the same plant path; every other run passes
  ``None``, three booleans and ``general=True`` and shares one specialisation (the two-link
  arm on scalars, any plant on arrays, plant effects, the delay lines, every law of the
  controller's step). numba inlines before it drops branches, so the helpers of the paths
  other than the paper's are compiled functions of their own, not inlined (a first
  ``paper.run`` with an empty cache compiled in 35-40 s instead of 57-74 s, measured side by
  side; the paper's laws alone in the step, ``general``, and no metric accumulators in
  ``simulate``'s, ``macc`` None, 11-13 s instead of 17-25 s).
* What is inlined, and how. numba's own inlining (``inline="always"``) runs the callee's
  front end again at every call site, before the loop is typed; LLVM's (``forceinline``)
  inlines the compiled callee, which is compiled once. The small functions called from many
  places (the sine and cosine, the two-link arm's acceleration, the laws' functions) are
  therefore ``forceinline``; the controller's step, with every law, is a call of its own once
  per sample (compiled once for the loop and the batches, once more for ``Controller.step``); the
  helpers called once here stay numba-inlined (a compiled function of their own costs a
  module and its optimisation each, and the loop then optimises their code again with its
  own). A first ``paper.run`` with an empty cache compiled in 25 s instead of 40-50 s,
  measured side by side, the case-1 run within 0-5 % of its speed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import _trig as TR
from ..controllers import kernels as CK
from ..controllers import laws as LW
from ..metrics import METRICS as METRIC_TABLE
from ..plants import kernels as PK
from ..plants.rk4 import (
    PAIR_BUF,
    pair_carry_on,
    pair_combine,
    pair_point,
    rk4_sample,
    rk4_steps,
    state_finite,
)
from . import effects as FX
from . import sampled as SP
from .status import RunStatus

# Status codes written to status[0] (.status.RunStatus, as plain integers for numba).
OK = int(RunStatus.OK)
NONFINITE_STATE = int(RunStatus.NONFINITE_STATE)
POSITION_BOUND = int(RunStatus.POSITION_BOUND)
VELOCITY_BOUND = int(RunStatus.VELOCITY_BOUND)
TORQUE_BOUND = int(RunStatus.TORQUE_BOUND)
SINGULAR_MASS = int(RunStatus.SINGULAR_MASS)
BAD_MEASUREMENT = int(RunStatus.BAD_MEASUREMENT)

# The sampled-data plumbing's constants (.sampled), re-exported: the loop's layout.
from .sampled import (  # noqa: E402, F401
    A_AFTER_COUNT,
    A_AFTER_SUM,
    A_IAE,
    A_ISE,
    A_ITAE,
    A_K_COUNT,
    A_K_MAX,
    A_K_SUM,
    A_LYAP_COUNT,
    A_LYAP_GAIN,
    A_LYAP_HOLD,
    A_LYAP_MAX,
    A_MAX_E,
    A_PREV_E,
    A_PREV_TAU,
    A_SUM_E2,
    A_SUM_TAU2,
    A_TDE_COUNT,
    A_TDE_SUM,
    A_TV,
    LOG_DQ,
    LOG_H,
    LOG_H_HAT,
    LOG_K_HAT,
    LOG_Q,
    LOG_S,
    LOG_TAU,
    N_ACC,
    N_LOG,
    VEL_CLEAN_DIFFERENCE,
    VEL_DIFFERENCE,
    VEL_MEASURED,
)

#: Largest measurement or actuation delay of a simulation [samples] (a delay line of this many
#: samples per joint is allocated for each).
MAX_DELAY_SAMPLES = 1000

# Rows of the finished metrics (shape (N_METRICS, n)): the metric table's keys, in its order.
METRICS = tuple(METRIC_TABLE)
M_RMSE, M_AFTER, M_MAX_E, M_IAE, M_ISE, M_ITAE, M_RMS_TAU, M_TV, M_TDE, M_K_MEAN, M_K_MAX = (
    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
M_LYAP_SHARE, M_LYAP_RATIO = 11, 12
N_METRICS = 13
#: Start [s] of ``rmse_after_1s`` (as metrics.summary).
SETTLE_TIME = 1.0


@njit(cache=True)
def disturbance_at(t, stage, d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table, out):
    """``tau_d(t)`` [N m]: sum of sinusoids and steps, plus the user table at ``stage``
    (the index of ``t`` on the grid of half substeps)."""
    n = out.shape[0]
    for i in range(n):
        out[i] = 0.0
    for r in range(d_amp.shape[0]):
        sin_prev = 0.0
        for i in range(n):
            # Same frequency and phase as the previous joint: same argument, same sine.
            if i == 0 or d_omega[r, i] != d_omega[r, i - 1] or d_phase[r, i] != d_phase[r, i - 1]:
                sin_prev = TR.sin(d_omega[r, i] * t + d_phase[r, i])
            out[i] += d_amp[r, i] * sin_prev
    for r in range(d_step_t.shape[0]):
        if t >= d_step_t[r]:
            for i in range(n):
                out[i] += d_step_v[r, i]
    if d_table.shape[0] > 0:
        for i in range(n):
            out[i] += d_table[stage, i]


@njit(cache=True)
def disturbance2(t, stage, d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table):
    """:func:`disturbance_at` for two joints, returning ``(tau_d1, tau_d2)`` [N m]."""
    out1 = 0.0
    out2 = 0.0
    for r in range(d_amp.shape[0]):
        s1 = TR.sin(d_omega[r, 0] * t + d_phase[r, 0])
        if d_omega[r, 1] != d_omega[r, 0] or d_phase[r, 1] != d_phase[r, 0]:
            s2 = TR.sin(d_omega[r, 1] * t + d_phase[r, 1])
        else:
            s2 = s1
        out1 += d_amp[r, 0] * s1
        out2 += d_amp[r, 1] * s2
    for r in range(d_step_t.shape[0]):
        if t >= d_step_t[r]:
            out1 += d_step_v[r, 0]
            out2 += d_step_v[r, 1]
    if d_table.shape[0] > 0:
        out1 += d_table[stage, 0]
        out2 += d_table[stage, 1]
    return out1, out2


@njit(cache=True, inline="always")
def _one_sine2(t, a1, w1, ph1, a2, w2, ph2, shared):
    """:func:`disturbance2` of a single sinusoid row and nothing else, on scalars: the same
    operations (``0.0 + amp sin(omega t + phase)``, one sine when ``shared``), so the same bits,
    without passing six arrays per stage."""
    s1 = TR.sin(w1 * t + ph1)
    s2 = s1 if shared else TR.sin(w2 * t + ph2)
    return 0.0 + a1 * s1, 0.0 + a2 * s2


#: The divergence check of one array (the stepping loop's, from Python).
_first_violation = SP.first_violation


@njit(cache=True, inline="always")
def _pair_steps(accel, disturbance, ctx, t, h, substeps, x, v, a0):
    """:func:`~tdcontrol.plants.rk4.rk4_steps` on pairs of scalars: ``(ok, x, v)``."""
    return rk4_steps(pair_point, pair_combine, accel, disturbance, pair_carry_on, ctx, t, h,
                     substeps, x, v, a0, PAIR_BUF)


@njit(cache=True, inline="always")
def _table_accel(ctx, t, x, v, d, out):
    """The two-link arm's acceleration from its parameter vector ``p``, the torque ``u``
    held (rk4_steps' ``accel`` on pairs; ``ctx = (p, u, dctx)``)."""
    p, u = ctx[0], ctx[1]
    ok, a1, a2 = PK.two_link_accel(p, t, x[0], x[1], v[0], v[1], u[0], u[1], d[0], d[1])
    return ok, (a1, a2)


@njit(cache=True, inline="always")
def _table_disturbance(ctx, t, sub, j):
    """``tau_d`` of two joints at stage ``j`` of substep ``sub`` of sample ``k``: one sinusoid
    row on scalars (the paper's, no arrays per stage), or :func:`disturbance2` with the
    table's stage index ``2 (k substeps + sub) + j``."""
    (k, substeps, one_sine, sa1, sw1, sp1, sa2, sw2, sp2, shared, d_amp, d_omega, d_phase,
     d_step_t, d_step_v, d_table) = ctx[2]
    if one_sine:
        return _one_sine2(t, sa1, sw1, sp1, sa2, sw2, sp2, shared)
    return disturbance2(t, 2 * (k * substeps + sub) + j, d_amp, d_omega, d_phase, d_step_t,
                        d_step_v, d_table)


@njit(cache=True)
def rk4_sample_two_link(p, t, h, substeps, q, dq, tau, ddq0, k, d_amp, d_omega, d_phase,
                         d_step_t, d_step_v, d_table):
    """Hold ``tau`` over one sample: ``substeps`` RK4 steps of the two-link arm from ``t``
    (:func:`~tdcontrol.plants.rk4.rk4_steps` on pairs), updating ``q``, ``dq`` in place; ``ddq0`` is
    the acceleration at ``t`` (the first stage). Returns False if the mass matrix stopped
    being positive definite."""
    # The paper's disturbance (one sinusoid row, no steps, no table) as scalars.
    one_sine = d_amp.shape[0] == 1 and d_step_t.shape[0] == 0 and d_table.shape[0] == 0
    sa1 = sw1 = sp1 = sa2 = sw2 = sp2 = 0.0
    shared = False
    if one_sine:
        sa1, sw1, sp1 = d_amp[0, 0], d_omega[0, 0], d_phase[0, 0]
        sa2, sw2, sp2 = d_amp[0, 1], d_omega[0, 1], d_phase[0, 1]
        shared = not (sw2 != sw1 or sp2 != sp1)
    dctx = (k, substeps, one_sine, sa1, sw1, sp1, sa2, sw2, sp2, shared, d_amp, d_omega,
            d_phase, d_step_t, d_step_v, d_table)
    ctx = (p, (tau[0], tau[1]), dctx)
    ok, x, v = _pair_steps(_table_accel, _table_disturbance, ctx, t, h, substeps, (q[0], q[1]),
                           (dq[0], dq[1]), (ddq0[0], ddq0[1]))
    q[0], q[1] = x
    dq[0], dq[1] = v
    return ok


@njit(cache=True, inline="always")
def _sine2(t, sine):
    """The disturbance of :func:`_rk4_sample_two_link_sine` [N m]: none, or one sinusoid
    shared by both joints, from the scalars of :func:`_sine_scalars`. The same operations as
    :func:`disturbance2` (``0.0 + amp sin(omega t + phase)``, one sine), so the same bits."""
    has, a1, a2, omega, phase = sine
    if not has:
        return 0.0, 0.0
    s = TR.sin(omega * t + phase)
    return 0.0 + a1 * s, 0.0 + a2 * s


@njit(cache=True)
def _sine_scalars(d_amp, d_omega, d_phase):
    """``(has, amp1, amp2, omega, phase)`` of a two-joint disturbance of at most one sinusoid
    row, shared by the joints (:func:`plant_path` takes the paper's path only then), read once
    per run."""
    if d_amp.shape[0] == 0:
        return False, 0.0, 0.0, 0.0, 0.0
    return True, d_amp[0, 0], d_amp[0, 1], d_omega[0, 0], d_phase[0, 0]


@njit(cache=True, inline="always")
def _folded_accel(actx, t, x1, x2, v1, v2, u1, u2, d1, d2):
    """The two-link arm's acceleration from its folded constants ``c0`` before ``t_payload``
    and ``c1`` from it on."""
    c0, c1, t_payload = actx
    return PK.two_link_accel_folded(c1 if t >= t_payload else c0, x1, x2, v1, v2, u1, u2, d1,
                                    d2)


@njit(cache=True, inline="always")
def _folded_pair_accel(ctx, t, x, v, d, out):
    """:func:`_folded_accel` as rk4_steps' ``accel`` on pairs (``ctx = (folded, u, sine)``)."""
    folded, u = ctx[0], ctx[1]
    ok, a1, a2 = _folded_accel(folded, t, x[0], x[1], v[0], v[1], u[0], u[1], d[0], d[1])
    return ok, (a1, a2)


@njit(cache=True, inline="always")
def _sine_disturbance(ctx, t, sub, j):
    """:func:`_sine2` as rk4_steps' ``disturbance`` (``ctx = (folded, u, sine)``)."""
    return _sine2(t, ctx[2])


@njit(cache=True)
def _rk4_sample_two_link_sine(c0, c1, t_payload, sine, t, h, substeps, x1, x2, v1, v2, u1,
                              u2, a1_0, a2_0):
    """:func:`rk4_sample_two_link` for a disturbance of at most one sinusoid shared by the
    joints (the paper's), on scalars only: the plant's constants ``c0`` (before
    ``t_payload``) and ``c1`` (from it on) come from
    :func:`~tdcontrol.plants.kernels.two_link_constants`, the sine from
    :func:`_sine_scalars`. No array is passed in, so the call touches no reference count
    (numba's atomic updates cost a tenth of the run when each sample passed ten arrays).

    Returns:
        ``(ok, q1, q2, dq1, dq2)`` after ``substeps`` RK4 steps of ``h`` [s] from ``t``;
        ``ok`` is False if the mass matrix stopped being positive definite.
    """
    ctx = ((c0, c1, t_payload), (u1, u2), sine)
    ok, x, v = _pair_steps(_folded_pair_accel, _sine_disturbance, ctx, t, h, substeps, (x1, x2),
                           (v1, v2), (a1_0, a2_0))
    return ok, x[0], x[1], v[0], v[1]


@njit(cache=True)
def simulate_run_fx(kind, p, q0, dq0, icfg, fcfg, gains, M_bar, state, model_kind, model_p,
                    ref, dt, substeps, d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table,
                    noise, vel_mode, bounds, log, status, status_value, wbounds, macc, wacc,
                    sine_path, pair_path, array_path, fx_path, general, meas_delay, act_delay,
                    eflags, eff):
    """Simulate ``ref.shape[0]`` control samples; returns how many were kept.

    Args:
        kind, p: the plant kernel (``plants.kernels``). q0 [rad], dq0 [rad/s]: shape (n,).
        icfg, fcfg, gains, M_bar, state: the controller kernel's arrays (``state`` is reset).
        model_kind, model_p: the nominal model of a model-based law (else unused).
        ref: reference, shape (N+1, 3, n): rows q_d, dq_d, ddq_d at each sample.
        dt: sample period [s]; substeps: RK4 steps per sample.
        d_*: disturbance terms (see :func:`disturbance_at`); ``d_table`` has 2 N substeps + 1
            rows, or none.
        noise: position noise [rad], shape (N+1, n), or (0, n) for none.
        vel_mode: ``VEL_*``.
        bounds: ``[q_max, dq_max, tau_max]``, divergence thresholds.
        log: out, shape (N_LOG, N+1, n), rows ``LOG_*``; shape (N_LOG, 0, n) logs nothing.
        status: out, int64 ``[code, sample, joint]``; status_value: out, float64 ``[value]``.
        wbounds: metric windows ``[t_lo, t_hi]`` [s] (slack included), shape (W, 2).
        macc: out, metric accumulators, shape (N_ACC, n) (zeroed here), or (0, n) for none;
            None: none, and the accumulators are not compiled (``simulate`` on the paper's
            path, which keeps the log; a batch passes arrays).
        wacc: out, per-window ``[sum e^2, count]``, shape (W, 2, n) (zeroed here), or None
            with ``macc``.
        sine_path, pair_path, array_path, fx_path: the plant's path (:func:`plant_path`):
            the two-link arm and the paper's disturbance on scalars, the two-link arm on
            scalars, any plant kernel on arrays, plant effects on arrays. ``None``: the path is
            not compiled (numba drops a branch on an argument that is ``None`` before it types
            the loop); ``False``: compiled, not taken; ``True``: taken. The paper's runs pass
            ``(True, None, None, None)``, the others ``None`` and three booleans, so there are
            two specialisations, and the paper's compiles only its own path.
        general: None on the paper's path, True on the others: without it the loop compiles
            no delay line and the controller's step only the paper's laws
            (:data:`tdcontrol.controllers.kernels.PAPER_LAWS`).
        meas_delay: the controller sees the measurement of ``meas_delay`` >= 0 samples
            earlier (the first one before that); act_delay: the plant receives the torque
            commanded ``act_delay`` >= 0 samples earlier (zero before; ``tau`` logs it).
        eflags, eff: the plant effects (:mod:`.effects`), the ``FX_*`` word and the
            ``(N_EFF, n)`` parameters, read on the effects' path (``fx_path``,
            :func:`_fx_sample`; ``tau`` logs the torque commanded).
    """
    n_samples = ref.shape[0]
    n = q0.shape[0]
    h = dt / substeps
    law = icfg[0]
    q = q0.copy()
    dq = dq0.copy()
    q_prev_clean = q0.copy()
    # Every buffer of the run, allocated once (measurement, controller, torque, model, plant,
    # RK4 stages, delay lines).
    (q_meas, dq_meas, out, work, tau, M_model, b_model, Mw, bw, tau_d, ddq0, stages,
     q_line, dq_line, q_seen, dq_seen, tau_line) = _buffers(n, meas_delay, act_delay)
    zta, fxw = _fx_states(q0, dq0, fx_path)
    use_dq = vel_mode != VEL_DIFFERENCE
    do_log = log.shape[1] > 0
    sine, folded = _path_constants(p, sine_path, d_amp, d_omega, d_phase)
    dist = (d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table)
    after_lo = SETTLE_TIME - 1e-9 * max(1.0, SETTLE_TIME)
    _reset_status(status, status_value)
    acc, lyap = _start_metrics(law, gains, M_bar, macc, wacc)
    dh = np.empty(n)  # the TDE error h - h_hat

    _measure(q, dq, q_prev_clean, noise, 0, VEL_DIFFERENCE, dt, q_meas, dq_meas, fx_path,
             eflags, eff)
    CK.reset_state(state, q_meas, gains)

    for k in range(n_samples):
        t = k * dt
        _measure(q, dq, q_prev_clean, noise, k, vel_mode, dt, q_meas, dq_meas, fx_path, eflags,
                 eff)
        _delay(q_line, k, q_meas, q_seen, False, general)
        _delay(dq_line, k, dq_meas, dq_seen, False, general)
        if LW.is_model_based(law):
            _model_terms(law, model_kind, model_p, t, state, q_seen, dq_seen, use_dq, dt,
                         ref[k, 1], M_model, b_model, bw, tau_d, general)
        code = CK.controller_step(icfg, fcfg, gains, M_bar, state, q_seen, dq_seen, use_dq,
                                  ref[k], M_model, b_model, out, work, general)
        # The torque commanded act_delay samples ago, zero before the first one arrives.
        _delay(tau_line, k, out[0], tau, True, general)
        ok = _start_accel(kind, p, sine_path, pair_path, array_path, fx_path, sine, folded, t,
                          k, substeps, q, dq, tau, dist, tau_d, Mw, bw, ddq0, eflags, eff, zta,
                          fxw)
        if do_log:
            _log_sample(law, M_bar, q, dq, tau, out, ddq0, k, log)
        if macc is not None:
            if macc.shape[0] > 0:
                _accumulate(law, M_bar, ref[k, 0], q, tau, out, ddq0, k, t, dt, after_lo, acc,
                            wbounds, wacc, lyap, dh)
        if _sample_failed(code, ok, tau, bounds[2], k, status, status_value):
            return k + 1
        if k == n_samples - 1:
            break

        ok = _advance(kind, p, sine_path, pair_path, array_path, fx_path, sine, folded, t, h, k,
                      substeps, q, dq, tau, ddq0, dist, tau_d, Mw, bw, stages, eflags, eff, zta,
                      fxw)
        if _advance_failed(ok, q, dq, bounds, k + 1, status, status_value):
            return k + 1
    return n_samples


@njit(cache=True, inline="always")
def _fx_states(q0, dq0, fx_path):
    """The effects' plant states (rows ``_ZTA_*``): no bristle deflection, no actuator torque,
    an elastic joint's motor where the link is (the spring unloaded) at t = 0; and their
    integrator's scratch (:func:`_fx_sample`), rows only on the effects' path."""
    n = q0.shape[0]
    zta = np.zeros((4, n))
    for i in range(n):
        zta[_ZTA_TH, i] = q0[i]
        zta[_ZTA_DTH, i] = dq0[i]
    rows = 0
    if fx_path is not None:
        if fx_path:
            rows = _FX_ROWS
    return zta, np.empty((rows, 4 * n))


@njit(cache=True, inline="always")
def _delay(line, k, x, out, zero_first, general):
    """:func:`.sampled.delay`, or on the paper's path (``general`` None, no delays) the copy
    it makes of ``x`` into ``out`` when the line has one row."""
    if general is not None:
        SP.delay(line, k, x, out, zero_first)
        return
    for i in range(x.shape[0]):
        out[i] = x[i]


@njit(cache=True, inline="always")
def _reset_status(status, status_value):
    """A run's status before its first sample: OK, no sample, no joint, no value."""
    status[0] = OK
    status[1] = -1
    status[2] = -1
    status_value[0] = 0.0


@njit(cache=True, inline="always")
def _measure(q, dq, q_prev_clean, noise, k, vel_mode, dt, q_meas, dq_meas, fx_path, eflags,
             eff):
    """Sample ``k``'s measurement (:func:`.sampled.measure`), through the encoder's
    quantisation when that effect is on (the effects' path)."""
    SP.measure(q, dq, q_prev_clean, noise, k, vel_mode, dt, q_meas, dq_meas)
    if fx_path is not None:
        if eflags & FX.FX_ENCODER:
            FX.quantise(q_meas, eff)


@njit(cache=True, inline="always")
def _advance_failed(ok, q, dq, bounds, k, status, status_value):
    """Whether the state reached at sample ``k`` ends the run, with its status written: a
    failed solve while the state is finite (a singular mass matrix), or a state beyond its
    bounds (:func:`.sampled.check_state`). A stage that went non-finite also fails the solve:
    it is reported as the state blow-up it is, with its joint, not as a singular matrix."""
    if not ok and state_finite(q, dq):
        status[0] = SINGULAR_MASS
        status[1] = k
        return True
    return SP.check_state(q, dq, bounds[0], bounds[1], k, status, status_value)


@njit(cache=True, inline="always")
def _buffers(n, meas_delay, act_delay):
    """The buffers of :func:`simulate_run_fx` for ``n`` joints and the delays [samples]: the
    measurement, the controller's outputs and scratch, the torque applied, the model's terms,
    the plant's scratch, the RK4 stages of the generic path (:func:`_rk4_sample_generic`) and
    the delay lines (:func:`.sampled.delay`, delay + 1 rows each)."""
    return (np.empty(n), np.zeros(n), np.empty((4, n)), np.empty((4, n)), np.empty(n),
            np.zeros((n, n)), np.zeros(n), np.empty((n, n)), np.empty(n), np.empty(n),
            np.empty(n), (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                          np.empty(n), np.empty(n), np.empty(n)),
            np.empty((meas_delay + 1, n)),
            np.zeros((meas_delay + 1, n)), np.empty(n), np.zeros(n),
            np.zeros((act_delay + 1, n)))


@njit(cache=True, inline="always")
def _advance(kind, p, sine_path, pair_path, array_path, fx_path, sine, folded, t, h, k,
             substeps, q, dq, tau, ddq0, dist, tau_d, Mw, bw, stages, eflags, eff, zta, fxw):
    """Hold ``tau`` over sample ``k`` by the run's path (the four arguments of
    :func:`plant_path`): ``substeps`` RK4 steps of ``h`` [s] from ``t``, ``q`` and ``dq``
    (with effects, their states ``zta``) updated in place; False if a solve failed.

    Each path is tested on its own argument, first ``is not None`` (numba prunes that branch
    when the argument of the compiled function is None, and only then: not through a tuple),
    then its value."""
    d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table = dist
    if sine_path is not None:
        if sine_path:
            c0, c1, t_payload = folded
            ok, q[0], q[1], dq[0], dq[1] = _rk4_sample_two_link_sine(
                c0, c1, t_payload, sine, t, h, substeps, q[0], q[1], dq[0], dq[1], tau[0],
                tau[1], ddq0[0], ddq0[1])
            return ok
    if pair_path is not None:
        if pair_path:
            return rk4_sample_two_link(p, t, h, substeps, q, dq, tau, ddq0, k, d_amp, d_omega,
                                       d_phase, d_step_t, d_step_v, d_table)
    if array_path is not None:
        if array_path:
            return _rk4_sample_generic(kind, p, t, h, substeps, k, q, dq, tau, ddq0, d_amp,
                                       d_omega, d_phase, d_step_t, d_step_v, d_table, tau_d,
                                       Mw, bw, stages)
    if fx_path is not None:
        if fx_path:
            return _fx_sample(kind, p, eflags, eff, t, h, k, substeps, q, dq, zta, tau, dist,
                              tau_d, Mw, bw, fxw)
    return False  # not reached: one path is taken


def plant_path(kind: int, n: int, eflags: int, d_amp, d_omega, d_phase, d_step_t, d_table, *,
               paper_step: bool, delays, generic: bool = False) -> tuple:
    """The path of the fused loop for a run (or a batch, with the disturbance arrays stacked
    by run): ``(sine_path, pair_path, array_path, fx_path, general)`` for
    :func:`simulate_run_fx`.

    The paper's plant path, ``sine_path`` True and the other three None: the two-link arm on
    scalars without plant effects (nor ``generic``, the array path the tests compare it with)
    under at most one sinusoid with the same frequency and phase on both joints, no steps and
    no table (in every run of a batch). Every other run, ``None`` and three booleans, one of
    them True: plant effects (``eflags``), the extended state on arrays; else the two-link arm
    on scalars; else any plant kernel on arrays. ``general`` is None for a controller within
    the paper's step (``paper_step``, from :func:`tdcontrol.controllers.kernels.paper_step`)
    without delays (``delays``: measurement and actuation [samples]) on the paper's plant path,
    True otherwise. So the paper's runs, ``(True, None, None, None, None)``, compile nothing of
    the other paths, laws and delays; another law or a delay on the paper's arm keeps its plant
    path (``(True, None, None, None, True)``, a specialisation of its own), and every other
    run shares one. The paths give the same numbers bit for bit where they overlap (the tests
    compare them). Two different sines stay off the paper's plant path: there a compiler may
    evaluate both where a branch would skip one (math intrinsics are speculatable)."""
    fx = eflags != 0
    pair = not fx and kind == PK.KIND_TWO_LINK and n == 2 and not generic
    shared = (pair and d_amp.shape[-2] <= 1 and d_step_t.shape[-1] == 0
              and d_table.shape[0] == 0
              and bool(np.all(d_omega[..., 1] == d_omega[..., 0]))
              and bool(np.all(d_phase[..., 1] == d_phase[..., 0])))
    if shared:
        return True, None, None, None, None if paper_step and not any(delays) else True
    return None, pair, not (pair or fx), fx, True


@njit(cache=True, inline="always")
def _path_constants(p, sine_path, d_amp, d_omega, d_phase):
    """What the paper's scalar path reads once per run: the sine's scalars
    (:func:`_sine_scalars`) and ``folded = (c0, c1, t_payload)``, the plant's parameter
    products before and after the payload time; zeros on the other paths."""
    sine = (False, 0.0, 0.0, 0.0, 0.0)
    zero = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    folded = (zero, zero, 0.0)
    if sine_path is not None:
        sine = _sine_scalars(d_amp, d_omega, d_phase)
        folded = (PK.two_link_constants(p, False), PK.two_link_constants(p, True),
                  p[PK.P_PAYLOAD_T])
    return sine, folded


@njit(cache=True, inline="always")
def _start_accel(kind, p, sine_path, pair_path, array_path, fx_path, sine, folded, t, k,
                 substeps, q, dq, tau, dist, tau_d, Mw, bw, ddq0, eflags, eff, zta, fxw):
    """``ddq0``, the acceleration at ``t`` under the new torque (the first RK4 stage and the
    logged ``h``; with effects, every rate of the start into ``fxw``), by the run's path
    (tested as in :func:`_advance`); False if the solve failed."""
    d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table = dist
    if sine_path is not None:
        if sine_path:
            d1, d2 = _sine2(t, sine)
            ok, ddq0[0], ddq0[1] = _folded_accel(folded, t, q[0], q[1], dq[0], dq[1], tau[0],
                                                 tau[1], d1, d2)
            return ok
    if pair_path is not None:
        if pair_path:
            return _start_accel_pair(p, t, k, substeps, q, dq, tau, d_amp, d_omega, d_phase,
                                     d_step_t, d_step_v, d_table, ddq0)
    if array_path is not None:
        if array_path:
            disturbance_at(t, 2 * k * substeps, d_amp, d_omega, d_phase, d_step_t, d_step_v,
                           d_table, tau_d)
            return PK.plant_accel(kind, p, t, q, dq, tau, tau_d, Mw, bw, ddq0)
    if fx_path is not None:
        if fx_path:
            return _fx_start(kind, p, eflags, eff, t, k, substeps, q, dq, zta, tau, dist,
                             tau_d, Mw, bw, ddq0, fxw)
    return False  # not reached: one path is taken


@njit(cache=True)
def _start_accel_pair(p, t, k, substeps, q, dq, tau, d_amp, d_omega, d_phase, d_step_t,
                      d_step_v, d_table, ddq0):
    """:func:`_start_accel` of the two-link arm on scalars under any disturbance
    (:func:`disturbance2`). Compiled on its own, not inlined: numba inlines before it drops
    the branches of the paths a run does not take, so inlined it would cost every other path
    its front end."""
    d1, d2 = disturbance2(t, 2 * k * substeps, d_amp, d_omega, d_phase, d_step_t, d_step_v,
                          d_table)
    ok, ddq0[0], ddq0[1] = PK.two_link_accel(p, t, q[0], q[1], dq[0], dq[1], tau[0], tau[1],
                                             d1, d2)
    return ok


@njit(cache=True, inline="always")
def _reset_metrics(macc, wacc):
    """Zero the metric accumulators of a run (``K_max`` starts at ``-inf``)."""
    for i in range(macc.shape[1]):
        for r in range(N_ACC):
            macc[r, i] = 0.0
        macc[A_K_MAX, i] = -np.inf
        for w in range(wacc.shape[0]):
            wacc[w, 0, i] = 0.0
            wacc[w, 1, i] = 0.0


@njit(cache=True, inline="always")
def _model_terms(law, model_kind, model_p, t, state, q_seen, dq_seen, use_dq, dt, dq_ref,
                 M_model, b_model, bw, fr, general):
    """The nominal model's terms for a model-based law: ``M(q)`` and ``C dq + G`` at the
    measured state, its friction at the reference velocity (see ComputedTorque; the friction of
    a model handed without it is zero); for PD plus gravity ``G(q) = C(q, 0) 0 + G(q)``
    alone (not on the paper's path, ``general`` None)."""
    if general is not None and law == LW.LAW_PD_GRAVITY:
        for i in range(bw.shape[0]):
            bw[i] = 0.0
        PK.plant_terms(model_kind, model_p, t, q_seen, bw, M_model, b_model)
        return
    CK.velocity_estimate(state, q_seen, dq_seen, use_dq, dt, bw)
    PK.plant_terms(model_kind, model_p, t, q_seen, bw, M_model, b_model)
    PK.plant_friction(model_kind, model_p, dq_ref, fr)
    for i in range(b_model.shape[0]):
        b_model[i] += fr[i]


@njit(cache=True, inline="always")
def _start_metrics(law, gains, M_bar, macc, wacc):
    """``(acc, lyap)`` of a run with metric accumulators: ``macc`` flat (as
    :func:`.sampled.accumulate_sample` indexes it), zeroed, and the Lyapunov hypothesis's gain
    per joint and ``M_bar^-1`` (:func:`.sampled.lyapunov_setup`); ``(None, None)`` without
    (``macc`` None, so none of it is compiled)."""
    if macc is None:
        return None, None
    if macc.shape[0] > 0:
        _reset_metrics(macc, wacc)
    return macc.reshape(macc.shape[0] * macc.shape[1]), SP.lyapunov_setup(law, gains, M_bar)


@njit(cache=True, inline="always")
def _h_true(law, M_bar, tau, ddq0, i):
    """Joint ``i``'s true lumped dynamics of eq. (3), ``h = tau - M_bar ddq`` [N m], at the
    instant the new torque starts to act (analysis only; the controller never sees it); NaN
    for a model-based law, which has no ``M_bar`` (as the stepping loop)."""
    if LW.is_model_based(law):
        return np.nan
    a = 0.0
    for j in range(ddq0.shape[0]):
        a += M_bar[i, j] * ddq0[j]
    return tau[i] - a


@njit(cache=True, inline="always")
def _log_sample(law, M_bar, q, dq, tau, out, ddq0, k, log):
    """Sample ``k``'s log row, per joint, with the true ``h`` (:func:`_h_true`)."""
    for i in range(q.shape[0]):
        SP.log_row(log, k, i, q[i], dq[i], tau[i], out[1, i], out[2, i], out[3, i],
                   _h_true(law, M_bar, tau, ddq0, i))


@njit(cache=True, inline="always")
def _accumulate(law, M_bar, q_d, q, tau, out, ddq0, k, t, dt, after_lo, acc, wbounds, wacc,
                lyap, dh):
    """Sample ``k``'s metric update, per joint: those of the true error ``q_d - q``, as
    Result.error and metrics.summary, and the Lyapunov hypothesis's with
    ``delta = M_bar^-1 (h - h_hat)`` (``lyap`` from :func:`_start_metrics`, ``dh`` a scratch
    of n)."""
    n = q.shape[0]
    lyap_gain, lyap_diag, lyap_inv = lyap
    # The previous sample's period is t[k] - t[k-1] on the grid t = k dt.
    period = t - (k - 1) * dt
    t_prev = (k - 1) * dt
    for i in range(n):
        e = q_d[i] - q[i]
        dh[i] = _h_true(law, M_bar, tau, ddq0, i) - out[2, i]
        SP.accumulate_sample(acc, i, n, k, period, t_prev, t >= after_lo, e, tau[i], dh[i],
                             out[3, i])
        for w in range(wbounds.shape[0]):
            if t >= wbounds[w, 0] and t <= wbounds[w, 1]:
                wacc[w, 0, i] += e * e
                wacc[w, 1, i] += 1.0
    # delta needs h - h_hat of every joint (a non-diagonal M_bar couples them).
    for i in range(n):
        SP.accumulate_lyapunov(acc, i, n, SP.lyapunov_delta(i, dh, M_bar, lyap_diag,
                                                            lyap_inv), lyap_gain[i])


@njit(cache=True, inline="always")
def _sample_failed(code, ok, tau, tau_max, k, status, status_value):
    """The checks of a sample before the plant advances: a measurement the controller
    refused, a torque that is not finite or beyond ``tau_max`` [N m], a mass matrix that is
    not positive definite at the sample's start. Writes the status and returns True if so."""
    if code == CK.STEP_BAD_MEASUREMENT:
        status[0] = BAD_MEASUREMENT
        status[1] = k
        return True
    j_bad = SP.first_violation(tau, tau_max)
    if j_bad >= 0:
        status[0] = TORQUE_BOUND
        status[1] = k
        status[2] = j_bad
        status_value[0] = tau[j_bad]
        return True
    if not ok:
        status[0] = SINGULAR_MASS
        status[1] = k
        return True
    return False


@njit(cache=True)
def _rk4_sample_generic(kind, p, t, h, substeps, k, q, dq, tau, ddq0, d_amp, d_omega,
                        d_phase, d_step_t, d_step_v, d_table, tau_d, Mw, bw, stages):
    """Hold ``tau`` over sample ``k`` on any plant kernel: ``substeps`` RK4 steps of ``h`` [s]
    from ``t`` (:func:`tdcontrol.plants.rk4.rk4_sample`, into the eight buffers ``stages``,
    allocated once per run), updating ``q``, ``dq`` in place; ``ddq0`` is the acceleration at
    ``t``. Returns False if a solve failed. Compiled on its own, as
    :func:`_start_accel_pair` is (one call per sample; its RK4 stages are inlined here)."""
    ctx = (kind, p, tau, tau_d, Mw, bw, k * substeps, d_amp, d_omega, d_phase, d_step_t,
           d_step_v, d_table)
    return rk4_sample(_generic_accel, _generic_disturbance, ctx, t, h, substeps, q, dq, ddq0,
                      stages)


@njit(cache=True, inline="always")
def _generic_accel(ctx, t, q, dq, tau_d, out):
    """The plant kernel's acceleration under the stage's disturbance ``tau_d`` (rk4_steps'
    ``accel``)."""
    kind, p, tau, Mw, bw = ctx[0], ctx[1], ctx[2], ctx[4], ctx[5]
    return PK.plant_accel(kind, p, t, q, dq, tau, tau_d, Mw, bw, out), out


@njit(cache=True, inline="always")
def _generic_disturbance(ctx, t, sub, j):
    """:func:`disturbance_at` of stage ``j`` of substep ``sub`` into the context's ``tau_d``,
    returned (rk4_steps' ``disturbance``; a table's row is ``2 (k substeps + sub) + j``)."""
    disturbance_at(t, 2 * (ctx[6] + sub) + j, ctx[7], ctx[8], ctx[9], ctx[10], ctx[11],
                   ctx[12], ctx[3])
    return ctx[3]


# The effects' extended state (_fx_sample) in rows of its scratch, each 4 n long: positions
# (q, the motor angle theta of an elastic joint, then 2 n unused entries), rates (dq, dtheta, the
# LuGre bristle z, the actuator torque), their rates at the sample's start (ddq, ddtheta, dz,
# dta), the torque reaching eq. (1) (n entries), then rk4_sample's eight stage buffers.
_FX_Q, _FX_V, _FX_A0, _FX_U, _FX_STAGES = 0, 1, 2, 3, 4
_FX_ROWS = 12
# Rows of the effects' plant states beside q, dq (zta): LuGre z [rad], actuator torque [N m],
# motor angle [rad] and rate [rad/s] of an elastic joint.
_ZTA_Z, _ZTA_TA, _ZTA_TH, _ZTA_DTH = 0, 1, 2, 3


@njit(cache=True, inline="always")
def _fx_pack(q, dq, zta, xq, xv):
    """The state ``(q, dq, z, tau_a, theta, dtheta)`` (``zta`` rows ``_ZTA_*``) as the extended
    pair ``xq``, ``xv`` of length 4 n."""
    n = q.shape[0]
    for i in range(n):
        xq[i] = q[i]
        xq[n + i] = zta[_ZTA_TH, i]
        xq[2 * n + i] = 0.0
        xq[3 * n + i] = 0.0
        xv[i] = dq[i]
        xv[n + i] = zta[_ZTA_DTH, i]
        xv[2 * n + i] = zta[_ZTA_Z, i]
        xv[3 * n + i] = zta[_ZTA_TA, i]


@njit(cache=True, inline="always")
def _fx_rates(ctx, t, xq, xv, tau_d, out):
    """One stage with plant effects (rk4_sample's ``accel`` on the extended state): the rates
    ``ddtheta``, ``dz``, ``dta`` and the torque ``u`` reaching the plant
    (:func:`.effects.effect_terms`), then ``ddq`` under ``u``
    (:func:`~tdcontrol.plants.kernels.plant_accel`) into ``out`` (``ddq, ddtheta, dz, dta``);
    False if the solve failed.

    The motor angle is a second-order state like ``q``; the bristle state and the actuator
    torque are first-order states carried as extra velocities (their positions are unused), so
    rk4_sample's stage points and weights give every state the classical RK4 step: one
    integrator for all."""
    kind, p, flags, eff, tau, Mw, bw, u = (ctx[0], ctx[1], ctx[2], ctx[3], ctx[4], ctx[6],
                                           ctx[7], ctx[8])
    n = tau.shape[0]
    q, dq, th, dth = xq[:n], xv[:n], xq[n:2 * n], xv[n:2 * n]
    z, ta = xv[2 * n:3 * n], xv[3 * n:]
    FX.effect_terms(flags, eff, q, dq, z, ta, th, dth, tau, u, out[2 * n:3 * n], out[3 * n:],
                    out[n:2 * n])
    return PK.plant_accel(kind, p, t, q, dq, u, tau_d, Mw, bw, out[:n]), out


@njit(cache=True, inline="always")
def _fx_disturbance(ctx, t, sub, j):
    """:func:`disturbance_at` of stage ``j`` of substep ``sub`` into the context's ``tau_d``
    (rk4_sample's ``disturbance``; a table's row is ``2 (k substeps + sub) + j``), returned."""
    disturbance_at(t, 2 * (ctx[9] + sub) + j, ctx[10], ctx[11], ctx[12], ctx[13], ctx[14],
                   ctx[15], ctx[5])
    return ctx[5]


@njit(cache=True, inline="always")
def _fx_context(kind, p, flags, eff, k, substeps, tau, dist, tau_d, Mw, bw, w):
    """rk4_sample's context for :func:`_fx_rates` and :func:`_fx_disturbance` at sample ``k``."""
    d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table = dist
    return (kind, p, flags, eff, tau, tau_d, Mw, bw, w[_FX_U, :tau.shape[0]], k * substeps,
            d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table)


@njit(cache=True)
def _fx_start(kind, p, flags, eff, t, k, substeps, q, dq, zta, tau, dist, tau_d, Mw, bw, ddq0,
              w):
    """The rates at the start of sample ``k`` with plant effects (into ``w``'s start row, for
    :func:`_fx_sample`), ``ddq0`` (the logged ``h``) among them; False if the solve failed."""
    ctx = _fx_context(kind, p, flags, eff, k, substeps, tau, dist, tau_d, Mw, bw, w)
    _fx_pack(q, dq, zta, w[_FX_Q], w[_FX_V])
    ok = _fx_rates(ctx, t, w[_FX_Q], w[_FX_V], _fx_disturbance(ctx, t, 0, 0), w[_FX_A0])[0]
    for i in range(q.shape[0]):
        ddq0[i] = w[_FX_A0, i]
    return ok


@njit(cache=True)
def _fx_sample(kind, p, flags, eff, t, h, k, substeps, q, dq, zta, tau, dist, tau_d, Mw, bw,
               w):
    """Hold ``tau`` over sample ``k`` with plant effects: ``substeps`` RK4 steps of ``h`` [s]
    (:func:`tdcontrol.plants.rk4.rk4_sample`) of the state ``(q, dq, z, tau_a)`` (``zta``
    rows z, tau_a), updated in place, from the start rates :func:`_fx_start` left in ``w``.
    Returns False at once when a solve failed while the state is still finite."""
    n = q.shape[0]
    ctx = _fx_context(kind, p, flags, eff, k, substeps, tau, dist, tau_d, Mw, bw, w)
    xq, xv = w[_FX_Q], w[_FX_V]
    _fx_pack(q, dq, zta, xq, xv)
    ok = rk4_sample(_fx_rates, _fx_disturbance, ctx, t, h, substeps, xq, xv, w[_FX_A0],
                    (w[_FX_STAGES], w[_FX_STAGES + 1], w[_FX_STAGES + 2], w[_FX_STAGES + 3],
                     w[_FX_STAGES + 4], w[_FX_STAGES + 5], w[_FX_STAGES + 6],
                     w[_FX_STAGES + 7]))
    for i in range(n):
        q[i] = xq[i]
        dq[i] = xv[i]
        zta[_ZTA_TH, i] = xq[n + i]
        zta[_ZTA_DTH, i] = xv[n + i]
        zta[_ZTA_Z, i] = xv[2 * n + i]
        zta[_ZTA_TA, i] = xv[3 * n + i]
    return ok


#: The one compiled entry of the fused loop from Python (``simulate``, and the tests that compare
#: its paths and accumulators, so that they load the kernel ``simulate`` compiled). The loop
#: itself, not a compiled wrapper around it: numba optimises a caller's module again with every
#: compiled callee linked in, so a wrapper spent 2-5 s of a first run optimising the loop twice.
run_loop = simulate_run_fx


@njit(cache=True)
def finish_metrics(macc, wacc, n_done, dt, out, wout):
    """Turn the accumulators of a run that kept ``n_done`` samples into the metrics of
    :func:`tdcontrol.metrics.summary`: ``out`` shape (N_METRICS, n) rows ``M_*``, ``wout``
    shape (W, n) the RMSE of each window. NaN where a metric is undefined (no sample after
    1 s or in a window, no finite TDE error or gain, no Lyapunov gain)."""
    n = macc.shape[1]
    # The last kept sample reuses the period before it (one sample alone has none).
    period = (n_done - 1) * dt - (n_done - 2) * dt if n_done >= 2 else 0.0
    t_last = (n_done - 1) * dt
    for i in range(n):
        e = macc[A_PREV_E, i]
        iae = macc[A_IAE, i] + abs(e) * period
        ise = macc[A_ISE, i] + e * e * period
        itae = macc[A_ITAE, i] + t_last * abs(e) * period
        out[M_RMSE, i] = math.sqrt(macc[A_SUM_E2, i] / n_done)
        cnt = macc[A_AFTER_COUNT, i]
        out[M_AFTER, i] = math.sqrt(macc[A_AFTER_SUM, i] / cnt) if cnt > 0 else np.nan
        out[M_MAX_E, i] = macc[A_MAX_E, i]
        out[M_IAE, i] = iae
        out[M_ISE, i] = ise
        out[M_ITAE, i] = itae
        out[M_RMS_TAU, i] = math.sqrt(macc[A_SUM_TAU2, i] / n_done)
        out[M_TV, i] = macc[A_TV, i]
        cnt = macc[A_TDE_COUNT, i]
        out[M_TDE, i] = math.sqrt(macc[A_TDE_SUM, i] / cnt) if cnt > 0 else np.nan
        cnt = macc[A_K_COUNT, i]
        out[M_K_MEAN, i] = macc[A_K_SUM, i] / cnt if cnt > 0 else np.nan
        out[M_K_MAX, i] = macc[A_K_MAX, i] if cnt > 0 else np.nan
        cnt = macc[A_LYAP_COUNT, i]
        gain = macc[A_LYAP_GAIN, i]
        peak = macc[A_LYAP_MAX, i]
        out[M_LYAP_SHARE, i] = macc[A_LYAP_HOLD, i] / cnt if cnt > 0 else np.nan
        out[M_LYAP_RATIO, i] = (np.nan if not cnt > 0 else
                                (peak / gain if gain > 0.0 else np.inf))
        for w in range(wacc.shape[0]):
            cnt = wacc[w, 1, i]
            wout[w, i] = math.sqrt(wacc[w, 0, i] / cnt) if cnt > 0 else np.nan
