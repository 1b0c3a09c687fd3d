"""The fused compiled simulation loop: sampled-data control of an analytic plant.

One call runs a whole simulation without returning to Python: every ``dt`` the controller
kernel reads the (noisy) measurement and produces a torque that is held constant (zero-order
hold) while the plant integrates with ``substeps`` fixed RK4 steps. The disturbance is evaluated
at every RK4 stage. Failures are status codes, never exceptions (the caller turns them into a
``Result.status``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .controllers import _kernels as CK
from .plants import _kernels as PK

# Status codes written to status[0].
OK = 0
NONFINITE_STATE = 1
POSITION_BOUND = 2
VELOCITY_BOUND = 3
TORQUE_BOUND = 4
SINGULAR_MASS = 5
BAD_MEASUREMENT = 6

# Where the controller's velocity comes from.
VEL_DIFFERENCE = 0  # backward differences of the (noisy) measured position
VEL_MEASURED = 1  # a velocity sensor (the true velocity)
VEL_CLEAN_DIFFERENCE = 2  # backward differences of the clean position (noise variant A)

# Rows of the logging array ``log`` (shape (7, N+1, n)).
LOG_Q, LOG_DQ, LOG_TAU, LOG_H, LOG_H_HAT, LOG_K_HAT, LOG_S = 0, 1, 2, 3, 4, 5, 6
N_LOG = 7


@njit(cache=True)
def disturbance_at(t, stage, d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table, out):
    """``tau_d(t)`` [N m]: sum of sinusoids and steps, plus the user table at ``stage``
    (the index of ``t`` on the grid of half substeps)."""
    n = out.shape[0]
    for i in range(n):
        out[i] = 0.0
    for r in range(d_amp.shape[0]):
        for i in range(n):
            out[i] += d_amp[r, i] * math.sin(d_omega[r, i] * t + d_phase[r, i])
    for r in range(d_step_t.shape[0]):
        if t >= d_step_t[r]:
            for i in range(n):
                out[i] += d_step_v[r, i]
    if d_table.shape[0] > 0:
        for i in range(n):
            out[i] += d_table[stage, i]


@njit(cache=True)
def _first_violation(x, bound):
    """Index of the first entry that is non-finite or exceeds ``bound`` in magnitude, or -1."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]) or abs(x[i]) > bound:
            return i
    return -1


@njit(cache=True)
def run_loop(kind, p, q0, dq0, icfg, fcfg, gains, M_bar, state, model_kind, model_p,
             ref, dt, substeps, d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table,
             noise, vel_mode, bounds, log, status, status_value):
    """Simulate ``ref.shape[0]`` control samples; returns how many were logged.

    Args:
        kind, p: the plant kernel (``plants._kernels``). q0 [rad], dq0 [rad/s]: shape (n,).
        icfg, fcfg, gains, M_bar, state: the controller kernel's arrays (``state`` is reset).
        model_kind, model_p: the nominal model of the computed-torque law (else unused).
        ref: reference, shape (N+1, 3, n): rows q_d, dq_d, ddq_d at each sample.
        dt: sample period [s]; substeps: RK4 steps per sample.
        d_*: disturbance terms (see :func:`disturbance_at`); ``d_table`` has 2 N substeps + 1
            rows, or none.
        noise: position noise [rad], shape (N+1, n), or (0, n) for none.
        vel_mode: ``VEL_*``.
        bounds: ``[q_max, dq_max, tau_max]``, divergence thresholds.
        log: out, shape (N_LOG, N+1, n), rows ``LOG_*``.
        status: out, int64 ``[code, sample, joint]``; status_value: out, float64 ``[value]``.
    """
    n_samples = ref.shape[0]
    n = q0.shape[0]
    h = dt / substeps
    law = icfg[0]
    q = q0.copy()
    dq = dq0.copy()
    q_meas = np.empty(n)
    dq_meas = np.zeros(n)
    q_prev_clean = q0.copy()
    out = np.empty((4, n))
    work = np.empty((4, n))
    M_model = np.zeros((n, n))
    b_model = np.zeros(n)
    Mw = np.empty((n, n))
    bw = np.empty(n)
    tau_d = np.empty(n)
    ddq0 = np.empty(n)
    kq = np.empty((4, n))
    kv = np.empty((4, n))
    qs = np.empty(n)
    dqs = np.empty(n)
    has_noise = noise.shape[0] > 0
    use_dq = vel_mode != VEL_DIFFERENCE
    status[0] = OK
    status[1] = -1
    status[2] = -1
    status_value[0] = 0.0

    for i in range(n):
        q_meas[i] = q[i] + (noise[0, i] if has_noise else 0.0)
    CK.reset_state(state, q_meas, gains)

    for k in range(n_samples):
        t = k * dt
        for i in range(n):
            q_meas[i] = q[i] + (noise[k, i] if has_noise else 0.0)
            if vel_mode == VEL_MEASURED:
                dq_meas[i] = dq[i]
            elif vel_mode == VEL_CLEAN_DIFFERENCE:
                dq_meas[i] = (q[i] - q_prev_clean[i]) / dt
            q_prev_clean[i] = q[i]
        if law == CK.LAW_COMPUTED_TORQUE:
            # The model's C dq + G at the measured state, its friction at the reference
            # velocity (see ComputedTorque).
            CK.velocity_estimate(state, q_meas, dq_meas, use_dq, dt, bw)
            PK.plant_terms(model_kind, model_p, t, q_meas, bw, M_model, b_model)
            PK.plant_friction(model_kind, model_p, ref[k, 1], tau_d)
            for i in range(n):
                b_model[i] += tau_d[i]
        code = CK.controller_step(icfg, fcfg, gains, M_bar, state, q_meas, dq_meas, use_dq,
                                  ref[k], M_model, b_model, out, work)
        tau = out[0]
        disturbance_at(t, 2 * k * substeps, d_amp, d_omega, d_phase, d_step_t, d_step_v,
                       d_table, tau_d)
        ok = PK.plant_accel(kind, p, t, q, dq, tau, tau_d, Mw, bw, ddq0)
        for i in range(n):
            log[LOG_Q, k, i] = q[i]
            log[LOG_DQ, k, i] = dq[i]
            log[LOG_TAU, k, i] = tau[i]
            log[LOG_S, k, i] = out[1, i]
            log[LOG_H_HAT, k, i] = out[2, i]
            log[LOG_K_HAT, k, i] = out[3, i]
        # The true lumped dynamics of eq. (3), h = tau - M_bar ddq, at the instant the new
        # torque starts to act (analysis only; the controller never sees it).
        for i in range(n):
            if law == CK.LAW_COMPUTED_TORQUE:
                log[LOG_H, k, i] = np.nan
            else:
                acc = 0.0
                for j in range(n):
                    acc += M_bar[i, j] * ddq0[j]
                log[LOG_H, k, i] = tau[i] - acc
        if code == CK.STEP_BAD_MEASUREMENT:
            status[0] = BAD_MEASUREMENT
            status[1] = k
            return k + 1
        j_bad = _first_violation(tau, bounds[2])
        if j_bad >= 0:
            status[0] = TORQUE_BOUND
            status[1] = k
            status[2] = j_bad
            status_value[0] = tau[j_bad]
            return k + 1
        if not ok:
            status[0] = SINGULAR_MASS
            status[1] = k
            return k + 1
        if k == n_samples - 1:
            break

        for sub in range(substeps):
            ts = t + sub * h
            stage = 2 * (k * substeps + sub)
            # RK4 on (q, dq); k1 of the first substep is the acceleration computed above.
            if sub == 0:
                for i in range(n):
                    kv[0, i] = ddq0[i]
            else:
                disturbance_at(ts, stage, d_amp, d_omega, d_phase, d_step_t, d_step_v,
                               d_table, tau_d)
                ok = PK.plant_accel(kind, p, ts, q, dq, tau, tau_d, Mw, bw, kv[0])
            for i in range(n):
                kq[0, i] = dq[i]
                qs[i] = q[i] + 0.5 * h * kq[0, i]
                dqs[i] = dq[i] + 0.5 * h * kv[0, i]
            disturbance_at(ts + 0.5 * h, stage + 1, d_amp, d_omega, d_phase, d_step_t,
                           d_step_v, d_table, tau_d)
            ok &= PK.plant_accel(kind, p, ts + 0.5 * h, qs, dqs, tau, tau_d, Mw, bw, kv[1])
            for i in range(n):
                kq[1, i] = dqs[i]
                qs[i] = q[i] + 0.5 * h * kq[1, i]
                dqs[i] = dq[i] + 0.5 * h * kv[1, i]
            ok &= PK.plant_accel(kind, p, ts + 0.5 * h, qs, dqs, tau, tau_d, Mw, bw, kv[2])
            for i in range(n):
                kq[2, i] = dqs[i]
                qs[i] = q[i] + h * kq[2, i]
                dqs[i] = dq[i] + h * kv[2, i]
            disturbance_at(ts + h, stage + 2, d_amp, d_omega, d_phase, d_step_t, d_step_v,
                           d_table, tau_d)
            ok &= PK.plant_accel(kind, p, ts + h, qs, dqs, tau, tau_d, Mw, bw, kv[3])
            for i in range(n):
                kq[3, i] = dqs[i]
                q[i] += h / 6.0 * (kq[0, i] + 2.0 * kq[1, i] + 2.0 * kq[2, i] + kq[3, i])
                dq[i] += h / 6.0 * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])
            if not ok:
                status[0] = SINGULAR_MASS
                status[1] = k + 1
                return k + 1

        for i in range(n):
            if not (np.isfinite(q[i]) and np.isfinite(dq[i])):
                status[0] = NONFINITE_STATE
                status[1] = k + 1
                status[2] = i
                status_value[0] = q[i] if not np.isfinite(q[i]) else dq[i]
                return k + 1
        j_bad = _first_violation(q, bounds[0])
        if j_bad >= 0:
            status[0] = POSITION_BOUND
            status[1] = k + 1
            status[2] = j_bad
            status_value[0] = q[j_bad]
            return k + 1
        j_bad = _first_violation(dq, bounds[1])
        if j_bad >= 0:
            status[0] = VELOCITY_BOUND
            status[1] = k + 1
            status[2] = j_bad
            status_value[0] = dq[j_bad]
            return k + 1
    return n_samples
