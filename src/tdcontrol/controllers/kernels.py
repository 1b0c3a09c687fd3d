"""Compiled control laws of the TDC family, written once in the numba subset.

A controller is a pure step function over explicit state, so that the same law runs inside the
fused simulation loop (``tdcontrol.simulation._loop``), in batches, and in a user's real-time loop
(through :class:`tdcontrol.controllers.base.Controller`). Run with ``NUMBA_DISABLE_JIT=1`` these
functions are the readable reference implementation; the tests compare both paths.

Layout of the arrays (``n`` joints, delay ``L`` samples):

``icfg`` (int64): ``[law, switching, L, on_bad, user_law, velocity, filtered_tde, substeps]``;
``user_law`` is the address of a :func:`~tdcontrol.controllers.laws.law_function`
(``LAW_USER``), 0 otherwise; ``velocity`` the estimator's code (:mod:`.estimators`, ``EST_*``;
0 the backward differences), ``filtered_tde`` 1 for the filtered TDE (the torque history
low-passed as the acceleration is), ``substeps`` the Euler steps per sample of Levant's
differentiator.
``fcfg`` (float64): ``[dt, alpha]``: sample period [s], low-pass coefficient (1 = no filter).
``gains`` (float64, shape (NG, n)): one row per gain, rows named by the ``G_*`` constants (the
estimator's in ``G_V0, G_V1, G_V2``).
``state`` (float64, shape (ROW_HIST + 2 L + U + E, n)): the rows named ``ROW_*``, then the
delayed accelerations ``ddq(k-1) ... ddq(k-L)`` and applied torques ``tau(k-1) ... tau(k-L)``
(with the filtered TDE, the low-passed torques), then the ``U`` rows of the law's own state (a
user law's, or a comparison baseline's: PID's integral, tde-sta's ``w``, the NDOB's ``z`` and
``d_hat``), then the ``E`` rows of the velocity estimator (``E = 3``: position, velocity and
acceleration estimates; ``E = 0`` for backward differences).
``out`` (float64, shape (4, n)): rows ``tau, s, h_hat, K_hat`` of the current sample.

For the real-time step (:meth:`Controller.step`) the arrays live in two flat buffers, ``ibuf``
(int64: ``icfg`` then the offsets ``IB_*``) and ``fbuf`` (float64: ``fcfg``, ``gains``,
``M_bar``, ``state``, ``out``, ``work``, ``M_model``, ``b_model``, ``backup``), so that a call from
Python passes six arguments instead of thirteen (:func:`step_packed`); the dispatcher's
per-argument type check dominated the cost of a step. ``backup`` holds a copy of ``state`` and
``out`` taken before each real-time step, so that a step whose result is not finite (a finite but
huge measurement overflows) is undone and leaves the controller as it was.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._linalg import cholesky_solve

# The laws' codes, switching forms and gain rows are defined with the laws (.laws).
from . import estimators as EST
from . import laws as LW
from .laws import (  # noqa: F401  (re-exported: the kernel's layout)
    G_A,
    G_BETA,
    G_DELTA,
    G_ETA,
    G_K,
    G_K0,
    G_K1,
    G_K2,
    G_KD,
    G_KI,
    G_KMAX,
    G_KMIN,
    G_KP,
    G_LAM,
    G_PHI,
    G_RHO1,
    G_RHO2,
    G_TAU_MAX,
    G_V0,
    G_V1,
    G_V2,
    G_WRAP,
    G_XINV,
    LAW_ANTSM,
    LAW_CNTSM,
    LAW_COMPUTED_TORQUE,
    LAW_NTSM,
    LAW_PD_GRAVITY,
    LAW_PD_NDOB,
    LAW_PID,
    LAW_TDC,
    LAW_TDE_STA,
    LAW_USER,
    NG,
    SWITCH_SAT,
    SWITCH_SIGN,
    sat,
    sgn,
    sig,
)

# Reaction to a non-finite measurement (icfg[3]).
BAD_RAISE = 0
BAD_HOLD = 1

# Return codes of controller_step.
STEP_OK = 0
STEP_BAD_MEASUREMENT = 1  # nothing changed; the caller raises
STEP_HELD = 2  # last torque repeated, state untouched except the event count
STEP_BAD_SHAPE = 3  # (step_packed only) an input has the wrong shape; nothing changed
STEP_BAD_REF = 4  # (step_packed only) the reference is not finite; nothing changed
STEP_NOT_FINITE = 5  # (step_packed only) finite inputs gave a non-finite result; undone

# State rows.
ROW_Q_PREV = 0  # last good position measurement [rad]
ROW_DQ_PREV = 1  # velocity estimate of the previous sample [rad/s]
ROW_DDQ_FILT = 2  # low-pass filter state of the acceleration estimate [rad/s^2]
ROW_K_HAT = 3  # adaptive gain to use at the next sample, eq. (10)
ROW_S = 4  # last sliding variable
ROW_H_HAT = 5  # last TDE
ROW_TAU = 6  # last applied torque [N m]
ROW_META = 7  # [0]: samples processed, [1]: bad measurements held
ROW_HIST = 8

# Entries of ``icfg`` after the law's: the velocity estimator (.estimators), the filtered TDE
# and the estimator's substeps.
IC_VELOCITY, IC_FILTERED_TDE, IC_SUBSTEPS = 5, 6, 7

# Layout of ``ibuf`` after the N_ICFG entries of ``icfg``: n, then the offsets into ``fbuf`` of
# gains, M_bar, state (and its rows), out, work, M_model, b_model, backup, and its total length.
N_ICFG = 8
IB_N, IB_GAINS, IB_M_BAR, IB_STATE, IB_STATE_ROWS = 8, 9, 10, 11, 12
IB_OUT, IB_WORK, IB_M_MODEL, IB_B_MODEL, IB_BACKUP, IB_END = 13, 14, 15, 16, 17, 18
N_IBUF = 19
N_FCFG = 2

# What the ``general`` argument of controller_step leaves out when it is None: the step of the
# paper's runs (the four TDC laws and computed torque, backward differences, the plain TDE, no
# wrapped joint, a bad measurement refused). numba drops a branch on an argument that is None
# before it types the step, so that specialisation compiles none of the other laws, the
# velocity estimators, the filtered TDE nor the hold (a first run's compile: the loops pass
# None only on their paper path, :func:`tdcontrol.simulation._loop.plant_path`).
PAPER_LAWS = (LAW_TDC, LAW_NTSM, LAW_CNTSM, LAW_ANTSM, LAW_COMPUTED_TORQUE)


def paper_step(icfg, gains) -> bool:
    """Whether :func:`controller_step` runs this configuration with ``general=None`` (see
    :data:`PAPER_LAWS`): ``icfg`` and ``gains`` as in the module docstring (``gains`` of
    shape (NG, n), or (R, NG, n) for the runs of a batch)."""
    return (int(icfg[0]) in PAPER_LAWS and int(icfg[IC_VELOCITY]) == EST.EST_DIFFERENCE
            and int(icfg[IC_FILTERED_TDE]) == 0 and int(icfg[3]) == BAD_RAISE
            and not np.any(np.asarray(gains)[..., G_WRAP, :] != 0.0))


@njit(cache=True)
def wrap_angle(x):
    """``x`` [rad] wrapped to ``(-pi, pi]``: the shortest signed angle of a continuous joint."""
    return x + 2.0 * np.pi * np.floor((np.pi - x) / (2.0 * np.pi))


@njit(cache=True)
def state_rows(L):
    """Number of rows of the state array for a delay of ``L`` samples."""
    return ROW_HIST + 2 * L


@njit(cache=True)
def reset_state(state, q0, gains):
    """Start-up (docs/reproduction.md, item 5): ``q(-1) = q(-2) = q(0)``, ``tau(-1) = 0``,
    ``K_hat(0) = K0``. A velocity estimator's rows are zeroed with the rest; the first sample
    seeds its position with ``q(0)`` (kept in ``ROW_Q_PREV``) and its rates with zero (in
    ``controller_step``), since its rows are known from ``icfg``, which this function is not
    handed."""
    # Element loops rather than slice assignment: the same effect, and numba compiles them
    # without its broadcasting and error-message machinery (seconds of first-call time).
    for r in range(state.shape[0]):
        for i in range(state.shape[1]):
            state[r, i] = 0.0
    for i in range(state.shape[1]):
        state[ROW_Q_PREV, i] = q0[i]
        state[ROW_K_HAT, i] = gains[G_K0, i]


@njit(cache=True)
def _is_finite_vec(x):
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


@njit(cache=True, inline="always")
def _difference(a, b, wrap, general):
    """``a - b``, wrapped to ``(-pi, pi]`` when ``wrap`` is set (a continuous joint; never on
    the paper's step, ``general`` None); the plain difference otherwise, so the default path
    keeps its bits."""
    if general is not None:
        if wrap != 0.0:
            return wrap_angle(a - b)
    return a - b


@njit(cache=True)
def _hold(state, out):
    """Repeat the last sample's outputs and count the event (``on_bad_measurement="hold"``)."""
    for i in range(out.shape[1]):
        out[0, i] = state[ROW_TAU, i]
        out[1, i] = state[ROW_S, i]
        out[2, i] = state[ROW_H_HAT, i]
        out[3, i] = state[ROW_K_HAT, i]
    state[ROW_META, 1] += 1.0


@njit(cache=True)
def velocity_estimate(state, q, dq, use_dq, dt, out):
    """Velocity used by the law: measured ``dq`` or ``(q(k) - q(k-1)) / dt`` [rad/s] (the
    computed-torque baseline's; the TDC laws take theirs inside :func:`controller_step`)."""
    for i in range(q.shape[0]):
        if use_dq:
            out[i] = dq[i]
        else:
            out[i] = (q[i] - state[ROW_Q_PREV, i]) / dt


# A compiled function of its own, not numba-inlined into its callers (the fused loop's
# specialisations, the batch kernel, step_packed): every law is in it, and numba's inlining
# ran its front end again in each of them (half of the 10 s it cost a first run). The call once
# per sample is within the noise of a case-1 run (benchmarks/RESULTS.md, round 9); its own
# helpers are inlined into it. Two specialisations: the paper's (``general`` None: the fused
# loop's paper path, in simulate and in batches) and the general one (every other path and
# step_packed).
@njit(cache=True)
def controller_step(icfg, fcfg, gains, M_bar, state, q, dq, use_dq, ref, M_model, b_model, out,
                    work, general):
    """One control sample: measurement in, torque out; updates ``state`` in place.

    Args:
        icfg, fcfg, gains, M_bar, state: see the module docstring; ``M_bar`` shape (n, n).
        q: measured position [rad], shape (n,).
        dq: measured velocity [rad/s], shape (n,); read only when ``use_dq``.
        use_dq: take the velocity from ``dq`` instead of backward differences of ``q``.
        ref: reference rows ``q_d, dq_d, ddq_d``, shape (3, n).
        M_model, b_model: the model's ``M(q)`` (n, n) and ``C dq + G + Fr`` (n,) evaluated at the
            measurement (PD plus gravity: ``b_model = G(q)``); read only by the model-based
            laws. The NDOB law factors ``M_model`` in place once it has its torque: the
            callers evaluate it afresh before every sample.
        out: rows ``tau, s, h_hat, K_hat``, shape (4, n).
        work: scratch, shape (4, n).
        general: True, or None for the paper's step only (:data:`PAPER_LAWS`,
            :func:`paper_step`; the caller chooses it, not compiled otherwise).

    Returns:
        ``STEP_OK``, ``STEP_BAD_MEASUREMENT`` (state untouched) or ``STEP_HELD``.
    """
    law = icfg[0]
    L = icfg[2]
    dt = fcfg[0]

    if not _is_finite_vec(q) or (use_dq and not _is_finite_vec(dq)):
        if general is not None:
            if icfg[3] == BAD_HOLD:
                _hold(state, out)
                return STEP_HELD
        return STEP_BAD_MEASUREMENT

    # Scratch rows of ``work``, indexed in place (no views: a view costs an atomic
    # reference-count update on the hot path): 0 the bracket v, 1 the velocity estimate,
    # 2 the delayed acceleration, 3 the TDE.
    _estimate(icfg, state, gains, M_bar, q, dq, use_dq, L, dt, fcfg[1], work, general)
    _law(law, icfg[1] == SWITCH_SIGN, icfg[4], gains, state, q, ref, L, dt, out, work, general)
    _torque(law, gains, M_bar, M_model, b_model, state, ROW_HIST + 2 * L, out, work, general)
    if general is not None:
        if law == LAW_PD_NDOB:  # the observer needs the torque of this sample
            _observe(gains, state, ROW_HIST + 2 * L, dt, M_model, b_model, out, work)
    _commit(state, q, L, out, work, icfg[IC_FILTERED_TDE] != 0, fcfg[1], general)
    return STEP_OK


@njit(cache=True, inline="always")
def _estimate(icfg, state, gains, M_bar, q, dq, use_dq, L, dt, alpha, work, general):
    """The estimates of eq. (4): the velocity (measured, or the backward difference of ``q``)
    into ``work[1]``; the delayed acceleration ``ddq(k-1) = (dq(k) - dq(k-1)) / dt``,
    optionally low-passed (coefficient ``alpha``), pushed into its history so that
    ``ddq(k-L)`` is its last row, into ``work[2]``; the TDE
    ``h_hat = tau(k-L) - M_bar ddq(k-L)`` into ``work[3]``.

    With a velocity estimator (``icfg[IC_VELOCITY]``, :func:`_estimator`) its velocity (unless
    one is measured) and its acceleration estimate of this sample take the place of the
    differences; the acceleration goes through the same low-pass and history."""
    n = q.shape[0]
    first = state[ROW_META, 0] == 0.0
    acc_row0 = ROW_HIST
    tau_row0 = ROW_HIST + L
    kind = EST.EST_DIFFERENCE if general is None else icfg[IC_VELOCITY]
    if kind == EST.EST_DIFFERENCE:
        for i in range(n):
            if use_dq:
                work[1, i] = dq[i]
            else:
                work[1, i] = _difference(q[i], state[ROW_Q_PREV, i], gains[G_WRAP, i],
                                         general) / dt
    elif general is not None:
        _estimator(kind, icfg[IC_SUBSTEPS], state, gains, q, dq, use_dq, dt, first, work)
    for r in range(L - 1, 0, -1):
        for i in range(n):
            state[acc_row0 + r, i] = state[acc_row0 + r - 1, i]
    for i in range(n):
        if kind == EST.EST_DIFFERENCE:
            dq_prev = work[1, i] if first else state[ROW_DQ_PREV, i]
            ddq_raw = (work[1, i] - dq_prev) / dt
        else:
            ddq_raw = work[2, i]
        filt = state[ROW_DDQ_FILT, i] + alpha * (ddq_raw - state[ROW_DDQ_FILT, i])
        state[ROW_DDQ_FILT, i] = filt
        state[acc_row0, i] = filt
        work[2, i] = state[acc_row0 + L - 1, i]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += M_bar[i, j] * work[2, j]
        work[3, i] = state[tau_row0 + L - 1, i] - acc


# forceinline (LLVM's inlining), not numba's: compiled only where a general step is, and once.
@njit(cache=True, forceinline=True)
def _estimator(kind, substeps, state, gains, q, dq, use_dq, dt, first, work):
    """A velocity estimator's sample (:mod:`.estimators`), joint by joint, on its state rows
    (the last ``EST_ROWS`` of ``state``; seeded at the first sample with ``q(0)``, which
    :func:`reset_state` keeps in ``ROW_Q_PREV``, and zero rates): its velocity into ``work[1]``
    (a measured ``dq`` wins when given) and its acceleration into ``work[2]``."""
    r0 = state.shape[0] - EST.EST_ROWS
    for i in range(q.shape[0]):
        if first:
            state[r0, i] = state[ROW_Q_PREV, i]
            state[r0 + 1, i] = 0.0
            state[r0 + 2, i] = 0.0
        if kind == EST.EST_LEVANT:
            z0, z1, z2 = EST.levant_update(state[r0, i], state[r0 + 1, i], state[r0 + 2, i],
                                           q[i], gains[G_V0, i], gains[G_V1, i],
                                           gains[G_V2, i], dt, substeps, gains[G_WRAP, i])
        else:
            z0, z1, z2 = EST.kalman_update(state[r0, i], state[r0 + 1, i], state[r0 + 2, i],
                                           q[i], gains[G_V0, i], gains[G_V1, i],
                                           gains[G_V2, i], dt, gains[G_WRAP, i])
        state[r0, i] = z0
        state[r0 + 1, i] = z1
        state[r0 + 2, i] = z2
        work[1, i] = dq[i] if use_dq else z1
        work[2, i] = z2


@njit(cache=True, inline="always")
def _law(law, sign_switch, user_law, gains, state, q, ref, L, dt, out, work, general):
    """The law (:mod:`.laws`), joint by joint: eq. (7), the bracket ``v`` into ``work[0]``,
    ``s`` and ``K_hat`` into ``out``, and eq. (10) for the next sample; a user law (at address
    ``user_law``) or a comparison baseline (:func:`_comparison_law`) with its state rows after
    the histories."""
    n = q.shape[0]
    sliding = LW.is_sliding(law)
    law_row0 = ROW_HIST + 2 * L  # where the law's own state starts
    user_rows = law_row0 * n  # the same, as an offset into the flat state
    for i in range(n):
        e = _difference(ref[0, i], q[i], gains[G_WRAP, i], general)
        de = ref[1, i] - work[1, i]
        K_hat = state[ROW_K_HAT, i]
        s = np.nan
        N = 0.0
        sig_s_beta = 0.0
        phi = gains[G_PHI, i]
        beta = gains[G_BETA, i]
        if sliding:
            k = gains[G_K, i]
            a = gains[G_A, i]
            s = LW.surface(e, k, sig(de, a))
            N = LW.ntsm_term(sig(de, 2.0 - a), a * k)
            if law != LAW_NTSM:
                sig_s_beta = sig(s, beta)
        if general is not None and law == LAW_USER:
            work[0, i] = LW.user_bracket(user_law, ref[2, i], e, de, dt, gains, state,
                                         user_rows, i, n)
        elif general is not None and _is_comparison(law):
            work[0, i], s = _comparison_law(law, ref[2, i], e, de, work[1, i], dt, gains,
                                            state, law_row0, i)
        else:
            work[0, i] = LW.bracket(law, sign_switch, ref[2, i], e, de, s, N, sig_s_beta,
                                    K_hat, gains[G_KP, i], gains[G_KD, i], gains[G_RHO1, i],
                                    gains[G_RHO2, i], phi,
                                    LW.phi_power_beta(law, sign_switch, phi, beta))
        out[1, i] = s
        out[3, i] = K_hat if law == LAW_ANTSM else np.nan
        if law == LAW_ANTSM:
            state[ROW_K_HAT, i] = LW.adapt(K_hat, s, dt * gains[G_ETA, i], gains[G_DELTA, i],
                                           gains[G_KMIN, i], gains[G_KMAX, i])


@njit(cache=True, inline="always")
def _is_comparison(law):
    """Whether ``law`` is one of the comparison baselines (:func:`_comparison_law`)."""
    return law == LAW_PID or law == LAW_PD_GRAVITY or law == LAW_PD_NDOB or law == LAW_TDE_STA


@njit(cache=True, forceinline=True)  # as _estimator
def _comparison_law(law, ddq_d, e, de, dq, dt, gains, state, r0, i):
    """The comparison baselines (:mod:`.laws`, ``docs/baselines.md``) for joint ``i``, their
    state in the rows from ``r0``: ``(value, s)`` with ``value`` PID's torque [N m], the PD
    torque of PD plus gravity [N m] (:func:`_torque` adds ``G(q)``), or the bracket ``v``
    [rad/s^2] of the NDOB's computed torque and of tde-sta; ``s`` tde-sta's linear surface
    (NaN for the others). ``dq`` is the velocity estimate [rad/s]."""
    if law == LAW_PID:
        z = LW.integrate(state[r0, i], dt, e)  # the integral includes this sample's error
        state[r0, i] = z
        return LW.pid_torque(e, de, z, gains[G_KP, i], gains[G_KI, i], gains[G_KD, i]), np.nan
    if law == LAW_PD_GRAVITY:
        return LW.pd_torque(e, de, gains[G_KP, i], gains[G_KD, i]), np.nan
    if law == LAW_PD_NDOB:
        # This sample's estimate, for _torque; the observer moves on once the torque is known.
        state[r0 + 1, i] = LW.ndob_estimate(state[r0, i], gains[G_XINV, i], dq)
        # The outer loop is computed torque's (eq. 6).
        return LW.bracket(LAW_COMPUTED_TORQUE, False, ddq_d, e, de, np.nan, 0.0, 0.0, 0.0,
                          gains[G_KP, i], gains[G_KD, i], 0.0, 0.0, 1.0, 1.0), np.nan
    lam = gains[G_LAM, i]
    s = LW.sta_surface(e, de, lam)
    w = state[r0, i]
    state[r0, i] = LW.sta_update(w, dt, gains[G_K2, i], s)  # w of the next sample
    return LW.sta_bracket(ddq_d, de, s, w, lam, gains[G_K1, i]), s


@njit(cache=True, inline="always")
def _torque(law, gains, M_bar, M_model, b_model, state, r0, out, work, general):
    """``tau = M_bar v + h_hat`` (computed torque: ``M(q) v + b``; PID: its own torque; PD plus
    gravity: ``PD + G(q)``; the NDOB: ``M(q) v + b - d_hat``, ``d_hat`` in state row
    ``r0 + 1``), within the torque limit, into ``out[0]``; ``h_hat`` into ``out[2]`` (NaN for
    the laws without a TDE)."""
    n = out.shape[1]
    for i in range(n):
        acc = 0.0
        if law == LAW_COMPUTED_TORQUE:
            for j in range(n):
                acc += M_model[i, j] * work[0, j]
            tau = acc + b_model[i]
            out[2, i] = np.nan
        elif general is not None and _is_comparison(law) and law != LAW_TDE_STA:
            tau = _comparison_torque(law, M_model, b_model, state, r0, work, i)
            out[2, i] = np.nan
        else:
            for j in range(n):
                acc += M_bar[i, j] * work[0, j]
            tau = acc + work[3, i]
            out[2, i] = work[3, i]
        out[0, i] = LW.clamp(tau, gains[G_TAU_MAX, i])


@njit(cache=True, forceinline=True)  # as _estimator
def _comparison_torque(law, M_model, b_model, state, r0, work, i):
    """Joint ``i``'s torque of PID (its own), PD plus gravity (``PD + G(q)``) and the NDOB
    (``M(q) v + b - d_hat``, ``d_hat`` in state row ``r0 + 1``) [N m], before the limit."""
    if law == LAW_PID:
        return work[0, i]
    if law == LAW_PD_GRAVITY:
        return work[0, i] + b_model[i]
    acc = 0.0
    for j in range(M_model.shape[1]):
        acc += M_model[i, j] * work[0, j]
    return acc + b_model[i] - state[r0 + 1, i]


@njit(cache=True, forceinline=True)  # as _estimator
def _observe(gains, state, r0, dt, M_model, b_model, out, work):
    """The NDOB of Chen et al. (2000) moved to the next sample once the torque is known:
    ``r = b_hat - tau - d_hat`` into ``work[3]``, ``M_hat(q)^-1 r`` into ``work[2]`` (both
    free once the torque is computed; ``M_model`` factored in place), then
    ``z <- z + dt X^-1 M_hat^-1 r`` (:func:`~.laws.ndob_update`). A mass matrix that is not
    positive definite makes ``z`` NaN, which the callers report."""
    n = out.shape[1]
    for i in range(n):
        work[3, i] = b_model[i] - out[0, i] - state[r0 + 1, i]
    ok = cholesky_solve(M_model, work[3], work[2])
    for i in range(n):
        m_inv_r = work[2, i] if ok else np.nan
        state[r0, i] = LW.ndob_update(state[r0, i], dt, gains[G_XINV, i], m_inv_r)


@njit(cache=True, inline="always")
def _commit(state, q, L, out, work, filtered, alpha, general):
    """Keep what the next sample needs: the applied torque pushed into its history (with the
    filtered TDE, ``filtered``, the torque low-passed as the acceleration is,
    ``F(k) = F(k-1) + alpha (tau(k) - F(k-1))``, ``F(-1) = 0``), the measurement, the velocity
    estimate and this sample's outputs; one more sample counted."""
    n = q.shape[0]
    tau_row0 = ROW_HIST + L
    if general is not None and filtered:
        for i in range(n):
            prev = state[tau_row0, i]  # F(k-1), the newest row of the history
            for r in range(L - 1, 0, -1):
                state[tau_row0 + r, i] = state[tau_row0 + r - 1, i]
            state[tau_row0, i] = prev + alpha * (out[0, i] - prev)
    else:
        for r in range(L - 1, 0, -1):
            for i in range(n):
                state[tau_row0 + r, i] = state[tau_row0 + r - 1, i]
        for i in range(n):
            state[tau_row0, i] = out[0, i]
    for i in range(n):
        state[ROW_Q_PREV, i] = q[i]
        state[ROW_DQ_PREV, i] = work[1, i]
        state[ROW_TAU, i] = out[0, i]
        state[ROW_S, i] = out[1, i]
        state[ROW_H_HAT, i] = out[2, i]
    state[ROW_META, 0] += 1.0


def packed_layout(n, state_rows):
    """``ibuf[N_ICFG:]`` for ``n`` joints and ``state_rows`` state rows: where each array of
    :func:`step_packed` starts in ``fbuf``, and the length of ``fbuf``."""
    sizes = (NG * n, n * n, state_rows * n, 4 * n, 4 * n, n * n, n, (state_rows + 4) * n)
    offsets = []
    pos = N_FCFG
    for size in sizes:
        offsets.append(pos)
        pos += size
    o_gains, o_m_bar, o_state, o_out, o_work, o_m_model, o_b_model, o_backup = offsets
    return [n, o_gains, o_m_bar, o_state, state_rows, o_out, o_work, o_m_model, o_b_model,
            o_backup, pos]


@njit(cache=True)
def _result_finite(law, state, out, user_row0):
    """Whether a step left only finite numbers where finite numbers belong: the torque, the
    velocity and acceleration estimates, ``K_hat``, ``s`` and ``h_hat`` for the laws that
    have them (``s`` is NaN by design for all but the sliding laws and tde-sta, ``h_hat`` for
    the laws without a TDE), and the law's own state (its rows from ``user_row0`` on: a user
    law's or a comparison baseline's; the paper's laws have none)."""
    sliding = LW.is_sliding(law) or law == LAW_TDE_STA
    tde = LW.has_tde(law)
    for r in range(user_row0, state.shape[0]):
        for i in range(state.shape[1]):
            if not np.isfinite(state[r, i]):
                return False
    for i in range(out.shape[1]):
        if not (np.isfinite(out[0, i]) and np.isfinite(state[ROW_DQ_PREV, i])
                and np.isfinite(state[ROW_DDQ_FILT, i]) and np.isfinite(state[ROW_K_HAT, i])):
            return False
        if sliding and not np.isfinite(out[1, i]):
            return False
        if tde and not np.isfinite(out[2, i]):
            return False
    return True


@njit(cache=True)
def step_packed(ibuf, fbuf, q, dq, use_dq, ref):
    """:func:`controller_step` on the packed buffers (see the module docstring).

    Returns the code of :func:`controller_step`, or ``STEP_BAD_SHAPE`` (nothing changed) if
    ``q``, ``dq`` (when ``use_dq``) or ``ref`` does not have the controller's shape. Unlike the
    fused simulation loop (which stops at the first non-finite torque), a real-time loop keeps
    calling, so one bad sample must not poison the state: a non-finite reference is refused
    (``STEP_BAD_REF``) and a step whose result is not finite is undone from ``backup``
    (``STEP_NOT_FINITE``); with ``on_bad_measurement="hold"`` both hold the last torque instead
    (``STEP_HELD``).
    """
    n = ibuf[IB_N]
    if q.shape[0] != n or ref.shape[0] != 3 or ref.shape[1] != n:
        return STEP_BAD_SHAPE
    if use_dq and dq.shape[0] != n:
        return STEP_BAD_SHAPE
    o = ibuf[IB_GAINS]
    gains = fbuf[o:o + NG * n].reshape((NG, n))
    o = ibuf[IB_M_BAR]
    M_bar = fbuf[o:o + n * n].reshape((n, n))
    o = ibuf[IB_STATE]
    state = fbuf[o:o + ibuf[IB_STATE_ROWS] * n].reshape((ibuf[IB_STATE_ROWS], n))
    o = ibuf[IB_OUT]
    out = fbuf[o:o + 4 * n].reshape((4, n))
    o = ibuf[IB_WORK]
    work = fbuf[o:o + 4 * n].reshape((4, n))
    o = ibuf[IB_M_MODEL]
    M_model = fbuf[o:o + n * n].reshape((n, n))
    o = ibuf[IB_B_MODEL]
    b_model = fbuf[o:o + n]
    hold = ibuf[3] == BAD_HOLD
    for r in range(3):
        for i in range(n):
            if not np.isfinite(ref[r, i]):
                if hold:
                    _hold(state, out)
                    return STEP_HELD
                return STEP_BAD_REF
    o = ibuf[IB_BACKUP]
    size = ibuf[IB_STATE_ROWS] * n
    n_out = 4 * n
    o_state = ibuf[IB_STATE]
    o_out = ibuf[IB_OUT]
    for j in range(size):
        fbuf[o + j] = fbuf[o_state + j]
    for j in range(n_out):
        fbuf[o + size + j] = fbuf[o_out + j]
    code = controller_step(ibuf[:N_ICFG], fbuf[:N_FCFG], gains, M_bar, state, q, dq, use_dq, ref,
                           M_model, b_model, out, work, True)
    if code != STEP_OK or _result_finite(ibuf[0], state, out, ROW_HIST + 2 * ibuf[2]):
        return code
    for j in range(size):
        fbuf[o_state + j] = fbuf[o + j]
    for j in range(n_out):
        fbuf[o_out + j] = fbuf[o + size + j]
    if hold:
        _hold(state, out)
        return STEP_HELD
    return STEP_NOT_FINITE


def step_entry():
    """The fastest callable for :func:`step_packed` from Python.

    The compiled overload for strided ('A') inputs ``q``, ``dq``, ``ref`` (so that any float64
    array of the right shape is read correctly), called directly: this skips the dispatcher's
    type resolution, a third of the cost of a step. Callers must pass float64 arrays of the
    right number of dimensions (``Controller.step`` checks). Falls back to the dispatcher when
    the JIT is disabled or numba does not expose the overload.
    """
    from numba import types

    compile_for = getattr(step_packed, "compile", None)
    if compile_for is None:  # NUMBA_DISABLE_JIT: a plain Python function
        return step_packed
    sig = (types.Array(types.int64, 1, "C"), types.Array(types.float64, 1, "C"),
           types.Array(types.float64, 1, "A"), types.Array(types.float64, 1, "A"),
           types.boolean, types.Array(types.float64, 2, "A"))
    try:
        compile_for(sig)
        return step_packed.overloads[sig].entry_point
    except (AttributeError, KeyError, TypeError):
        return step_packed
