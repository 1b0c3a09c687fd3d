"""The sampled-data plumbing of every compiled loop, written once.

What happens around the controller and the plant at each sample ``k`` (``t = k dt``), shared by
the fused loop (:mod:`._loop`), the MuJoCo loop (:mod:`.mujoco_loop`) and, for the metric
accumulators, the SIMD lanes (:mod:`._lanes`):

* :func:`measure`: the measurement, ``q + noise`` and the velocity the source gives;
* :func:`delay`: a delay line of ``d`` samples (a ring of ``d + 1``
  rows), for the measurement delay and the actuation delay;
* :func:`log_row`: one row of the log;
* :func:`accumulate_sample`: the per-sample update of the metric accumulators, and
  :func:`accumulate_lyapunov` that of the Lyapunov hypothesis (:func:`lyapunov_delta`,
  :func:`lyapunov_gain`);
* :func:`first_violation`, :func:`check_state`: the divergence checks and their status codes
  (:class:`~tdcontrol.simulation.status.RunStatus`).

All are compiled helpers inlined into their callers (an array passed to a call that is not
inlined costs an atomic reference-count update per call, on the hot path); the operations are
those the loops did before, in the same order, so the numbers keep their bits.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..controllers import laws as LW
from ..metrics import tde_inverse
from .status import RunStatus

# Status codes as plain integers (numba reads module-level integers as constants).
OK = int(RunStatus.OK)
NONFINITE_STATE = int(RunStatus.NONFINITE_STATE)
POSITION_BOUND = int(RunStatus.POSITION_BOUND)
VELOCITY_BOUND = int(RunStatus.VELOCITY_BOUND)

# Where the controller's velocity comes from.
VEL_DIFFERENCE = 0  # backward differences of the (noisy) measured position
VEL_MEASURED = 1  # a velocity sensor (the true velocity)
VEL_CLEAN_DIFFERENCE = 2  # backward differences of the clean position (noise variant A)

# Rows of the logging array ``log`` (shape (N_LOG, N+1, n)).
LOG_Q, LOG_DQ, LOG_TAU, LOG_H, LOG_H_HAT, LOG_K_HAT, LOG_S = 0, 1, 2, 3, 4, 5, 6
N_LOG = 7

# Rows of the metric accumulators (N_ACC per joint), updated every sample.
A_SUM_E2 = 0  # sum of e^2
A_MAX_E = 1  # max |e|
A_IAE = 2  # sum |e_k| dt_k, dt_k = t[k+1] - t[k] (the last sample reuses the period before)
A_ISE = 3  # sum e_k^2 dt_k
A_ITAE = 4  # sum t_k |e_k| dt_k
A_SUM_TAU2 = 5  # sum tau^2
A_TV = 6  # sum |tau_k - tau_{k-1}|
A_TDE_SUM = 7  # sum (h - h_hat)^2 over the samples where both are finite
A_TDE_COUNT = 8
A_K_SUM = 9  # sum K_hat over the samples where it is finite
A_K_COUNT = 10
A_K_MAX = 11
A_AFTER_SUM = 12  # sum e^2 over t >= SETTLE_TIME
A_AFTER_COUNT = 13
A_PREV_E = 14  # e of the previous sample: its period is known one sample later
A_PREV_TAU = 15
# The hypothesis K_i >= |delta_i| of the paper's Lyapunov argument (metrics.lyapunov_share),
# over the samples where delta_i is finite and the law has a gain K_i (the count):
A_LYAP_COUNT = 16
A_LYAP_HOLD = 17  # samples with |delta_i| <= K_i
A_LYAP_MAX = 18  # max |delta_i| (starts at 0)
A_LYAP_GAIN = 19  # K_i (NaN: the law has none), written every sample, read at the finish
N_ACC = 20


@njit(cache=True, inline="always")
def measure(q, dq, q_prev_clean, noise, k, vel_mode, dt, q_meas, dq_meas):
    """Sample ``k``'s measurement: ``q_meas = q + noise[k]`` [rad] (no noise when ``noise`` has
    no rows) and, by ``vel_mode``, ``dq_meas`` = the true velocity or the backward difference of
    the clean position [rad/s] (left as is for ``VEL_DIFFERENCE``: the controller
    differentiates ``q_meas`` itself). ``q_prev_clean`` becomes ``q``."""
    has_noise = noise.shape[0] > 0
    for i in range(q.shape[0]):
        q_meas[i] = q[i] + (noise[k, i] if has_noise else 0.0)
        if vel_mode == VEL_MEASURED:
            dq_meas[i] = dq[i]
        elif vel_mode == VEL_CLEAN_DIFFERENCE:
            dq_meas[i] = (q[i] - q_prev_clean[i]) / dt
        q_prev_clean[i] = q[i]


@njit(cache=True, inline="always")
def delay(line, k, x, out, zero_first):
    """A delay line of ``d`` samples (``line`` has ``d + 1`` rows, a ring: row ``k % (d + 1)``
    holds sample ``k``): store sample ``k`` of ``x`` and write sample ``k - d`` into ``out``.
    Before ``d`` samples have passed, ``out`` is the first sample (a measurement delay) or,
    with ``zero_first``, zero (an actuation delay: no torque acts before the first command
    arrives). With ``d = 0`` ``out`` is ``x`` and the line is not touched (the common case,
    kept free of the ring's arithmetic)."""
    rows = line.shape[0]
    if rows == 1:
        for i in range(x.shape[0]):
            out[i] = x[i]
        return
    for i in range(x.shape[0]):
        line[k % rows, i] = x[i]
    late = k - (rows - 1)
    seen = max(late, 0) % rows
    for i in range(out.shape[0]):
        out[i] = 0.0 if (zero_first and late < 0) else line[seen, i]


@njit(cache=True, inline="always")
def log_row(log, k, i, q, dq, tau, s, h_hat, K_hat, h_true):
    """Row ``k`` of joint ``i`` of the log: position, velocity, applied torque and the
    controller's ``s``, ``h_hat``, ``K_hat``, and the true lumped dynamics ``h`` of eq. (3)."""
    log[LOG_Q, k, i] = q
    log[LOG_DQ, k, i] = dq
    log[LOG_TAU, k, i] = tau
    log[LOG_S, k, i] = s
    log[LOG_H_HAT, k, i] = h_hat
    log[LOG_K_HAT, k, i] = K_hat
    log[LOG_H, k, i] = h_true


@njit(cache=True, inline="always")
def accumulate_sample(acc, at, stride, k, period, t_prev, after, e, tau, tde_err, K_hat):
    """Add sample ``k`` of one joint to its metric accumulators: row ``r`` is
    ``acc[r * stride + at]`` (the serial loop's ``(N_ACC, n)`` array flattened, or the lanes'
    layout). ``period = t_k - t_{k-1}`` and ``t_prev = t_{k-1}`` [s] (unused at ``k = 0``);
    ``after``: ``t_k`` is past the settling time; ``e`` [rad], ``tau`` [N m], ``tde_err = h -
    h_hat`` and ``K_hat`` (NaN where the law has none: not counted). Selects, not branches,
    so that a loop over lanes stays packed; sums start at +0.0 and never become -0.0, so adding
    nothing is the same as not adding."""
    abs_e = abs(e)
    acc[A_SUM_E2 * stride + at] += e * e
    m = acc[A_MAX_E * stride + at]
    acc[A_MAX_E * stride + at] = abs_e if (abs_e > m or k == 0) else m
    if k > 0:
        e_prev = acc[A_PREV_E * stride + at]
        acc[A_IAE * stride + at] += abs(e_prev) * period
        acc[A_ISE * stride + at] += e_prev * e_prev * period
        acc[A_ITAE * stride + at] += t_prev * abs(e_prev) * period
        acc[A_TV * stride + at] += abs(tau - acc[A_PREV_TAU * stride + at])
    acc[A_PREV_E * stride + at] = e
    acc[A_PREV_TAU * stride + at] = tau
    acc[A_SUM_TAU2 * stride + at] += tau * tau
    fin = np.isfinite(tde_err)
    s_old = acc[A_TDE_SUM * stride + at]
    acc[A_TDE_SUM * stride + at] = s_old + tde_err * tde_err if fin else s_old
    c_old = acc[A_TDE_COUNT * stride + at]
    acc[A_TDE_COUNT * stride + at] = c_old + 1.0 if fin else c_old
    fin = np.isfinite(K_hat)
    s_old = acc[A_K_SUM * stride + at]
    acc[A_K_SUM * stride + at] = s_old + K_hat if fin else s_old
    c_old = acc[A_K_COUNT * stride + at]
    acc[A_K_COUNT * stride + at] = c_old + 1.0 if fin else c_old
    m = acc[A_K_MAX * stride + at]
    acc[A_K_MAX * stride + at] = K_hat if (fin and K_hat > m) else m
    if after:
        acc[A_AFTER_SUM * stride + at] += e * e
        acc[A_AFTER_COUNT * stride + at] += 1.0


@njit(cache=True, inline="always")
def lyapunov_gain(law, k_min, rho2):
    """The gain ``K_i`` of law ``law`` that the paper's Lyapunov argument bounds the TDE error
    by (``metrics.LYAPUNOV_GAIN``): ``K_min`` for ANTSM, ``rho2`` for NTSM and CNTSM, NaN for
    the laws without a switching term."""
    if law == LW.LAW_ANTSM:
        return k_min
    if law == LW.LAW_NTSM or law == LW.LAW_CNTSM:
        return rho2
    return np.nan


@njit(cache=True, inline="always")
def lyapunov_setup(law, gains, M_bar):
    """What the Lyapunov accumulators need of a run, once: ``(gain, diagonal, inverse)``, the
    gain per joint (:func:`lyapunov_gain`), whether ``M_bar`` is diagonal and, if not, its
    inverse (``metrics.tde_inverse``; an empty array for a diagonal one)."""
    n = M_bar.shape[0]
    gain = np.empty(n)
    diagonal = True
    for i in range(n):
        gain[i] = lyapunov_gain(law, gains[LW.G_KMIN, i], gains[LW.G_RHO2, i])
        for j in range(n):
            if i != j and M_bar[i, j] != 0.0:
                diagonal = False
    inv = np.empty((0, 0)) if diagonal else tde_inverse(M_bar)
    return gain, diagonal, inv


@njit(cache=True, inline="always")
def lyapunov_delta(i, dh, M_bar, diagonal, inv):
    """``delta_i`` of eq. (16), ``(M_bar^-1 dh)_i`` [rad/s^2] with ``dh = h - h_hat`` of every
    joint: ``dh_i / M_bar_ii`` for a diagonal ``M_bar``, else the row sum of ``inv`` in joint
    order (as ``metrics.summary``)."""
    if diagonal:
        return dh[i] / M_bar[i, i]
    a = 0.0
    for j in range(dh.shape[0]):
        a = a + inv[i, j] * dh[j]
    return a


@njit(cache=True, inline="always")
def accumulate_lyapunov(acc, at, stride, delta, gain):
    """Add one sample of one joint to the Lyapunov accumulators (layout as
    :func:`accumulate_sample`): ``delta`` the TDE error of eq. (16) [rad/s^2], ``gain`` the
    law's ``K_i`` (NaN: none, nothing counted). Selects, not branches."""
    ad = abs(delta)
    use = np.isfinite(ad) & np.isfinite(gain)
    c_old = acc[A_LYAP_COUNT * stride + at]
    acc[A_LYAP_COUNT * stride + at] = c_old + 1.0 if use else c_old
    h_old = acc[A_LYAP_HOLD * stride + at]
    acc[A_LYAP_HOLD * stride + at] = h_old + 1.0 if (use & (ad <= gain)) else h_old
    m = acc[A_LYAP_MAX * stride + at]
    acc[A_LYAP_MAX * stride + at] = ad if (use & (ad > m)) else m
    acc[A_LYAP_GAIN * stride + at] = gain


@njit(cache=True, inline="always")
def first_violation(x, bound):
    """Index of the first entry that is non-finite or exceeds ``bound`` in magnitude, or -1."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]) or abs(x[i]) > bound:
            return i
    return -1


@njit(cache=True, inline="always")
def check_state(q, dq, q_max, dq_max, k, status, status_value):
    """The divergence checks of the state after a sample: the first joint whose position or
    velocity is not finite, then ``|q| > q_max`` [rad], then ``|dq| > dq_max`` [rad/s]. Writes
    ``(code, k, joint)`` to ``status`` and the value to ``status_value`` and returns True at the
    first one found."""
    for i in range(q.shape[0]):
        if not (np.isfinite(q[i]) and np.isfinite(dq[i])):
            return _stop(status, status_value, NONFINITE_STATE, k, i,
                         q[i] if not np.isfinite(q[i]) else dq[i])
    bad = first_violation(q, q_max)
    if bad >= 0:
        return _stop(status, status_value, POSITION_BOUND, k, bad, q[bad])
    bad = first_violation(dq, dq_max)
    if bad >= 0:
        return _stop(status, status_value, VELOCITY_BOUND, k, bad, dq[bad])
    return False


@njit(cache=True, inline="always")
def _stop(status, status_value, code, k, joint, value):
    """Write a run's stop: ``status = (code, sample k, joint)``, ``status_value = value``."""
    status[0] = code
    status[1] = k
    status[2] = joint
    status_value[0] = value
    return True
