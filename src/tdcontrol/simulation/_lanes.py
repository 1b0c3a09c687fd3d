"""The batch loop in SIMD lanes: sixteen runs of the two-link arm advanced by one instruction
stream.

:func:`simulate_run_fx` of :mod:`tdcontrol.simulation._loop` integrates one run at a time, so the
CPU's vector units (four or eight doubles per instruction) idle while a batch runs. Here a block
of :data:`LANES` runs is kept as a structure of arrays, one row of ``LANES`` values per
quantity with the run (the lane) innermost, and every loop over lanes does the same operation
for all sixteen runs: the compiler turns it into packed instructions. Per lane the operations are
those of the serial loop, in the same order (the mass-matrix terms whose operands are constants
of the run are computed once per block, as the same left-to-right products), so each run gives
the serial numbers bit for bit: the tests compare every metric of every run.

What the layout needs, and why the code looks as it does:

* Branch-free selects (``a if cond else b`` on values both computed) for ``sgn``, ``sat``, the
  adaptive law's clamp, the payload switch and the solve's failure, so that a lane loop has no
  branch to stop vectorisation.
* The scratch of a block is one flat array; a row starts at a constant multiple of ``LANES``
  and every lane loop has the constant trip count ``LANES``, so the compiler can prove that the
  rows a loop writes do not overlap the rows it reads (no run-time alias checks) and unrolls
  the loop into straight vector code. A block of fewer runs is padded with copies of its first
  run whose results are dropped.
* Sines and cosines are the simulator's own (:mod:`tdcontrol._trig`, which the serial loop
  uses too): selects and arithmetic, which pack. The C library's ``sin``, ``cos`` and ``pow``
  are calls with no vector form that numba can use without Intel's SVML (the llvmlite wheels on
  PyPI are built without it); ``pow`` and a trigonometric argument beyond ``_trig.MAX_ARG``
  sit in their own small lane loops, so that the arithmetic around them still vectorises.
* The reference ``q_d, dq_d, ddq_d`` and the stage times are the same for every run of a batch
  and are read once per sample for all lanes.
* Only the metrics are kept (a batch that asks for series takes the per-run path), accumulated
  per lane as the serial loop does and finished by :func:`_loop.finish_metrics`.

Blocks of lanes are spread over numba's threads (``prange``); a run's numbers do not depend on
its block, its lane or the number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .. import _trig as TR
from ..controllers import kernels as CK
from ..controllers import laws as LW
from ..metrics import inverse2
from ..plants import kernels as PK
from ..plants.rk4 import rk4_combine, rk4_point, rk4_steps
from . import _loop as LP
from . import sampled as SP

#: Runs advanced together by one block: sixteen doubles, two AVX-512 registers or four AVX2
#: ones. Measured, not derived: 200 runs of case 1 on 2 threads took 2.57-2.87 s with sixteen
#: lanes, 3.29-3.53 s with eight and 3.46-3.71 s with four (alternated, AMD EPYC with AVX-512;
#: benchmarks/RESULTS.md, round 11); more independent lanes per operation is the likely reason.
LANES = 16

# Rows of a block's scratch (each LANES values, the lane innermost). The run's constants:
# the products of the two-link terms whose operands are the run's parameters, before the
# payload switch (six rows from _R_M0) and after it (six from _R_M1); friction; payload time.
_R_M0, _R_M1 = 0, 6  # + 0 l2^2 m2, + 1 2 l1 l2 m2, + 2 l1^2 (m1 + m2), + 3 l1 l2 m2,
#                      + 4 l2 m2 g, + 5 (m1 + m2) l1 g
_R_PT, _R_FV1, _R_FV2, _R_FC1, _R_FC2 = 12, 13, 14, 15, 16
# The disturbance's single sine: amplitude, frequency [rad/s], phase per joint; 1.0 when the
# joints share frequency and phase (one sine serves both, as in the serial loop).
_R_DA1, _R_DW1, _R_DP1, _R_DA2, _R_DW2, _R_DP2, _R_DSH = 17, 18, 19, 20, 21, 22, 23
# Controller gains per joint (joint 2 at +1), hoisted where the serial law recomputes them
# (``2 - a``, ``a k``, ``phi^beta``, ``dt eta``: the same operations, so the same values).
_R_K, _R_A, _R_2MA, _R_AK, _R_PHI, _R_BETA, _R_PHIB = 24, 26, 28, 30, 32, 34, 36
_R_RHO1, _R_RHO2, _R_DTETA, _R_DELTA, _R_KMIN, _R_KMAX = 38, 40, 42, 44, 46, 48
_R_KP, _R_KD, _R_TMAX = 50, 52, 54
_R_ALPHA, _R_CDT = 56, 57  # the controller's low-pass coefficient and sample period [s]
_R_MB11, _R_MB12, _R_MB21, _R_MB22 = 58, 59, 60, 61
# State: plant (x = q, v = dq), controller rows, measurement.
_R_X1, _R_X2, _R_V1, _R_V2 = 62, 63, 64, 65
_R_QPREV, _R_DQPREV, _R_FILT, _R_KHAT = 66, 68, 70, 72  # per joint, +1 for joint 2
_R_QM, _R_DQM, _R_QCLEAN = 74, 76, 78
_R_TAU, _R_S, _R_HHAT, _R_KOUT = 80, 82, 84, 86  # this sample's controller outputs
_R_W, _R_DE, _R_E, _R_VB, _R_PDA, _R_PD2A, _R_PS, _R_N = 88, 90, 92, 94, 96, 98, 100, 102
# One RK4 stage: position and velocity in, disturbance, trigonometry, acceleration out.
_R_PX1, _R_PX2, _R_PV1, _R_PV2, _R_D1, _R_D2 = 104, 105, 106, 107, 108, 109
_R_COS1, _R_COS2, _R_SIN2, _R_COS12 = 110, 111, 112, 113
_R_ACC1, _R_ACC2, _R_OK = 114, 115, 116  # _R_OK: 1.0 if the mass matrix was positive definite
# The four stage slopes of a substep: velocities v, w, y, z and accelerations a, b, c, e
# (stage j, joint i at + 2 j + i); ddq(t_k) and its solve's success.
_R_KV, _R_KA = 117, 125
_R_A01, _R_A02, _R_OK0 = 133, 134, 135
_R_LIVE = 136  # 1.0 while the lane's RK4 of this sample has not failed (the serial loop breaks)
_R_OKSUB = 137  # 1.0 while every stage of this substep solved
_R_BIG = 138  # 1.0 where an argument is beyond _trig.MAX_ARG (the C library's then)
_N_ROWS = 139


@njit(cache=True, inline="always")
def _at(row, lane):
    """Index of ``lane`` in scratch row ``row``."""
    return row * LANES + lane


@njit(cache=True)
def _load_block(S, runs, p_all, fcfg_all, gains_all, M_bar_all, d_amp, d_omega, d_phase):
    """Copy the per-run constants of ``runs`` (LANES run indices) into the scratch ``S``."""
    n_sines = d_amp.shape[1]
    for lane in range(LANES):
        r = runs[lane]
        p = p_all[r]
        l1, l2, m1, g = p[PK.P_L1], p[PK.P_L2], p[PK.P_M1], p[PK.P_G]
        for row, m2 in ((_R_M0, p[PK.P_M2]), (_R_M1, p[PK.P_M2] + p[PK.P_PAYLOAD])):
            # The prefixes of the products of PK.two_link_terms_scalar, left to right.
            S[_at(row, lane)] = l2 * l2 * m2
            S[_at(row + 1, lane)] = 2.0 * l1 * l2 * m2
            S[_at(row + 2, lane)] = l1 * l1 * (m1 + m2)
            S[_at(row + 3, lane)] = l1 * l2 * m2
            S[_at(row + 4, lane)] = l2 * m2 * g
            S[_at(row + 5, lane)] = (m1 + m2) * l1 * g
        S[_at(_R_PT, lane)] = p[PK.P_PAYLOAD_T]
        S[_at(_R_FV1, lane)] = p[PK.P_FV1]
        S[_at(_R_FV2, lane)] = p[PK.P_FV2]
        S[_at(_R_FC1, lane)] = p[PK.P_FC1]
        S[_at(_R_FC2, lane)] = p[PK.P_FC2]
        if n_sines == 1:
            S[_at(_R_DA1, lane)] = d_amp[r, 0, 0]
            S[_at(_R_DW1, lane)] = d_omega[r, 0, 0]
            S[_at(_R_DP1, lane)] = d_phase[r, 0, 0]
            S[_at(_R_DA2, lane)] = d_amp[r, 0, 1]
            S[_at(_R_DW2, lane)] = d_omega[r, 0, 1]
            S[_at(_R_DP2, lane)] = d_phase[r, 0, 1]
            same = not (d_omega[r, 0, 1] != d_omega[r, 0, 0]
                        or d_phase[r, 0, 1] != d_phase[r, 0, 0])
            S[_at(_R_DSH, lane)] = 1.0 if same else 0.0
        S[_at(_R_CDT, lane)] = fcfg_all[r, 0]
        S[_at(_R_ALPHA, lane)] = fcfg_all[r, 1]
        G = gains_all[r]
        for i in range(2):
            S[_at(_R_K + i, lane)] = G[CK.G_K, i]
            S[_at(_R_A + i, lane)] = G[CK.G_A, i]
            S[_at(_R_2MA + i, lane)] = 2.0 - G[CK.G_A, i]
            S[_at(_R_AK + i, lane)] = G[CK.G_A, i] * G[CK.G_K, i]
            S[_at(_R_PHI + i, lane)] = G[CK.G_PHI, i]
            S[_at(_R_BETA + i, lane)] = G[CK.G_BETA, i]
            S[_at(_R_PHIB + i, lane)] = G[CK.G_PHI, i] ** G[CK.G_BETA, i]
            S[_at(_R_RHO1 + i, lane)] = G[CK.G_RHO1, i]
            S[_at(_R_RHO2 + i, lane)] = G[CK.G_RHO2, i]
            S[_at(_R_DTETA + i, lane)] = fcfg_all[r, 0] * G[CK.G_ETA, i]
            S[_at(_R_DELTA + i, lane)] = G[CK.G_DELTA, i]
            S[_at(_R_KMIN + i, lane)] = G[CK.G_KMIN, i]
            S[_at(_R_KMAX + i, lane)] = G[CK.G_KMAX, i]
            S[_at(_R_KP + i, lane)] = G[CK.G_KP, i]
            S[_at(_R_KD + i, lane)] = G[CK.G_KD, i]
            S[_at(_R_TMAX + i, lane)] = G[CK.G_TAU_MAX, i]
        Mb = M_bar_all[r]
        S[_at(_R_MB11, lane)] = Mb[0, 0]
        S[_at(_R_MB12, lane)] = Mb[0, 1]
        S[_at(_R_MB21, lane)] = Mb[1, 0]
        S[_at(_R_MB22, lane)] = Mb[1, 1]


@njit(cache=True, inline="always")
def _disturbance(S, nl, tt, n_sines, all_shared):
    """The disturbance at stage time ``tt`` [s] into rows D1, D2: ``0 + amp sin(omega t +
    phase)``, as ``_loop._one_sine2`` (0 without a sine), the sines of :mod:`tdcontrol._trig`
    in the packed loop (one per lane when ``all_shared``: every lane's joints share frequency
    and phase), an argument beyond ``MAX_ARG`` redone by the C library as ``_trig.sin`` does."""
    if n_sines == 0:
        for lane in range(nl):
            S[_at(_R_D1, lane)] = 0.0
            S[_at(_R_D2, lane)] = 0.0
        return
    for lane in range(nl):
        arg1 = S[_at(_R_DW1, lane)] * tt + S[_at(_R_DP1, lane)]
        arg2 = S[_at(_R_DW2, lane)] * tt + S[_at(_R_DP2, lane)]
        s1 = TR.sincos(arg1)[0]
        if all_shared:
            s2 = s1
        else:
            s2 = s1 if S[_at(_R_DSH, lane)] != 0.0 else TR.sincos(arg2)[0]
        S[_at(_R_D1, lane)] = s1
        S[_at(_R_D2, lane)] = s2
        S[_at(_R_BIG, lane)] = 0.0 if TR.in_range(arg1) and TR.in_range(arg2) else 1.0
    if _any_big(S, nl):
        for lane in range(nl):  # libm, alone
            if S[_at(_R_BIG, lane)] == 0.0:
                continue
            arg1 = S[_at(_R_DW1, lane)] * tt + S[_at(_R_DP1, lane)]
            arg2 = S[_at(_R_DW2, lane)] * tt + S[_at(_R_DP2, lane)]
            S[_at(_R_D1, lane)] = TR.sin(arg1)
            S[_at(_R_D2, lane)] = (S[_at(_R_D1, lane)] if S[_at(_R_DSH, lane)] != 0.0
                                   else TR.sin(arg2))
    for lane in range(nl):
        S[_at(_R_D1, lane)] = 0.0 + S[_at(_R_DA1, lane)] * S[_at(_R_D1, lane)]
        S[_at(_R_D2, lane)] = 0.0 + S[_at(_R_DA2, lane)] * S[_at(_R_D2, lane)]


@njit(cache=True, inline="always")
def _any_big(S, nl):
    """Whether a lane's row BIG is set (an argument beyond ``_trig.MAX_ARG``)."""
    big = 0.0
    for lane in range(nl):
        big += S[_at(_R_BIG, lane)]
    return big != 0.0


@njit(cache=True)
def _accel(S, nl, tt):
    """Forward dynamics of the arm (eq. 1) at stage time ``tt`` [s] for every lane: position
    rows PX, velocity rows PV, torque rows TAU, disturbance rows D in; ACC and OK out.

    The arithmetic of ``PK.two_link_accel`` operation for operation, its trigonometry
    :func:`tdcontrol._trig.arm_trig` (packed; a lane with an argument beyond ``MAX_ARG``
    redone by the C library, as there); where the mass matrix is not positive definite the
    lane gets the friction torques and OK = 0, as there.
    """
    for lane in range(nl):  # packed
        x1 = S[_at(_R_PX1, lane)]
        x2 = S[_at(_R_PX2, lane)]
        s1, c1 = TR.sincos(x1)
        s2, c2 = TR.sincos(x2)
        S[_at(_R_COS1, lane)] = c1
        S[_at(_R_COS2, lane)] = c2
        S[_at(_R_SIN2, lane)] = s2
        S[_at(_R_COS12, lane)] = c1 * c2 - s1 * s2
        S[_at(_R_BIG, lane)] = 0.0 if TR.arm_in_range(x1, x2) else 1.0
    if _any_big(S, nl):
        for lane in range(nl):  # libm, alone
            if S[_at(_R_BIG, lane)] == 0.0:
                continue
            c1, c2, s2, c12 = TR.arm_trig(S[_at(_R_PX1, lane)], S[_at(_R_PX2, lane)])
            S[_at(_R_COS1, lane)] = c1
            S[_at(_R_COS2, lane)] = c2
            S[_at(_R_SIN2, lane)] = s2
            S[_at(_R_COS12, lane)] = c12
    for lane in range(nl):  # packed arithmetic
        # The payload switch of PK.two_link_terms_scalar, a select per lane.
        after = tt >= S[_at(_R_PT, lane)]
        A = S[_at(_R_M1, lane)] if after else S[_at(_R_M0, lane)]
        Bc = S[_at(_R_M1 + 1, lane)] if after else S[_at(_R_M0 + 1, lane)]
        C = S[_at(_R_M1 + 2, lane)] if after else S[_at(_R_M0 + 2, lane)]
        D = S[_at(_R_M1 + 3, lane)] if after else S[_at(_R_M0 + 3, lane)]
        E = S[_at(_R_M1 + 4, lane)] if after else S[_at(_R_M0 + 4, lane)]
        F = S[_at(_R_M1 + 5, lane)] if after else S[_at(_R_M0 + 5, lane)]
        c2 = S[_at(_R_COS2, lane)]
        dq1 = S[_at(_R_PV1, lane)]
        dq2 = S[_at(_R_PV2, lane)]
        M11 = A + Bc * c2 + C
        M12 = A + D * c2
        M22 = A
        hh = D * S[_at(_R_SIN2, lane)]
        c_1 = -hh * dq2 * dq2 - 2.0 * hh * dq1 * dq2
        c_2 = hh * dq1 * dq1
        g12 = E * S[_at(_R_COS12, lane)]
        g_1 = g12 + F * S[_at(_R_COS1, lane)]
        f1 = S[_at(_R_FV1, lane)] * dq1 + S[_at(_R_FC1, lane)] * LW.sgn(dq1)
        f2 = S[_at(_R_FV2, lane)] * dq2 + S[_at(_R_FC2, lane)] * LW.sgn(dq2)
        r1 = S[_at(_R_TAU, lane)] - S[_at(_R_D1, lane)] - (c_1 + g_1) - f1
        r2 = S[_at(_R_TAU + 1, lane)] - S[_at(_R_D2, lane)] - (c_2 + g12) - f2
        det = M11 * M22 - M12 * M12
        ok = det > 0.0
        S[_at(_R_ACC1, lane)] = (M22 * r1 - M12 * r2) / det if ok else f1
        S[_at(_R_ACC2, lane)] = (M11 * r2 - M12 * r1) / det if ok else f2
        S[_at(_R_OK, lane)] = 1.0 if ok else 0.0


@njit(cache=True)
def _controller(S, nl, acc_hist, tau_hist, law, sign_switch, L, use_dq, first, rq1, rq2, rdq1,
                rdq2, rdd1, rdd2):
    """One sample of ``CK.controller_step`` for every lane (no wrapped joints, finite
    measurements): TDE (eq. 4), the law (eqs. 6, 11, 37-39), the adaptive gain (eq. 10), the
    torque limit; the outputs into rows TAU, S, HHAT, KOUT. ``acc_hist``, ``tau_hist``: the
    delayed accelerations and torques, index ``(r * 2 + i) * LANES + lane`` for ``r`` samples
    back (``L`` rows)."""
    sliding = law != CK.LAW_TDC
    # Velocity estimate, filtered acceleration estimate pushed into its history, TDE.
    for i in range(2):
        for lane in range(nl):
            qm = S[_at(_R_QM + i, lane)]
            cdt = S[_at(_R_CDT, lane)]
            w = S[_at(_R_DQM + i, lane)] if use_dq else (qm - S[_at(_R_QPREV + i, lane)]) / cdt
            dq_prev = w if first else S[_at(_R_DQPREV + i, lane)]
            ddq_raw = (w - dq_prev) / cdt
            filt = S[_at(_R_FILT + i, lane)]
            filt = filt + S[_at(_R_ALPHA, lane)] * (ddq_raw - filt)
            S[_at(_R_FILT + i, lane)] = filt
            S[_at(_R_W + i, lane)] = w
        for r in range(L - 1, 0, -1):
            for lane in range(nl):
                acc_hist[(r * 2 + i) * LANES + lane] = acc_hist[((r - 1) * 2 + i) * LANES + lane]
        for lane in range(nl):
            acc_hist[i * LANES + lane] = S[_at(_R_FILT + i, lane)]
    last = (L - 1) * 2 * LANES
    for lane in range(nl):
        a1 = acc_hist[last + lane]
        a2 = acc_hist[last + LANES + lane]
        S[_at(_R_HHAT, lane)] = tau_hist[last + lane] - (
            0.0 + S[_at(_R_MB11, lane)] * a1 + S[_at(_R_MB12, lane)] * a2)
        S[_at(_R_HHAT + 1, lane)] = tau_hist[last + LANES + lane] - (
            0.0 + S[_at(_R_MB21, lane)] * a1 + S[_at(_R_MB22, lane)] * a2)
    for lane in range(nl):
        S[_at(_R_E, lane)] = rq1 - S[_at(_R_QM, lane)]
        S[_at(_R_E + 1, lane)] = rq2 - S[_at(_R_QM + 1, lane)]
        S[_at(_R_DE, lane)] = rdq1 - S[_at(_R_W, lane)]
        S[_at(_R_DE + 1, lane)] = rdq2 - S[_at(_R_W + 1, lane)]
    if sliding:
        for i in range(2):
            for lane in range(nl):  # libm, alone
                ade = abs(S[_at(_R_DE + i, lane)])
                S[_at(_R_PDA + i, lane)] = ade ** S[_at(_R_A + i, lane)]
                S[_at(_R_PD2A + i, lane)] = ade ** S[_at(_R_2MA + i, lane)]
            for lane in range(nl):
                de = S[_at(_R_DE + i, lane)]
                S[_at(_R_S + i, lane)] = LW.surface(S[_at(_R_E + i, lane)],
                                                    S[_at(_R_K + i, lane)],
                                                    LW.sig_pow(de, S[_at(_R_PDA + i, lane)]))
                S[_at(_R_N + i, lane)] = LW.ntsm_term(LW.sig_pow(de, S[_at(_R_PD2A + i, lane)]),
                                                      S[_at(_R_AK + i, lane)])
            if law != CK.LAW_NTSM:
                for lane in range(nl):  # libm, alone
                    S[_at(_R_PS + i, lane)] = (abs(S[_at(_R_S + i, lane)])
                                               ** S[_at(_R_BETA + i, lane)])
    rdd = (rdd1, rdd2)
    for i in range(2):
        ref_dd = rdd[i]
        for lane in range(nl):
            K_hat = S[_at(_R_KHAT + i, lane)]
            s = S[_at(_R_S + i, lane)] if sliding else np.nan
            sig_s_beta = LW.sig_pow(s, S[_at(_R_PS + i, lane)]) if sliding else 0.0
            S[_at(_R_VB + i, lane)] = LW.bracket(
                law, sign_switch, ref_dd, S[_at(_R_E + i, lane)], S[_at(_R_DE + i, lane)], s,
                S[_at(_R_N + i, lane)], sig_s_beta, K_hat, S[_at(_R_KP + i, lane)],
                S[_at(_R_KD + i, lane)], S[_at(_R_RHO1 + i, lane)], S[_at(_R_RHO2 + i, lane)],
                S[_at(_R_PHI + i, lane)], S[_at(_R_PHIB + i, lane)])
            S[_at(_R_S + i, lane)] = s
            if law == CK.LAW_ANTSM:
                S[_at(_R_KOUT + i, lane)] = K_hat
                # Used from the next sample on.
                S[_at(_R_KHAT + i, lane)] = LW.adapt(
                    K_hat, s, S[_at(_R_DTETA + i, lane)], S[_at(_R_DELTA + i, lane)],
                    S[_at(_R_KMIN + i, lane)], S[_at(_R_KMAX + i, lane)])
            else:
                S[_at(_R_KOUT + i, lane)] = np.nan
    for lane in range(nl):
        v1 = S[_at(_R_VB, lane)]
        v2 = S[_at(_R_VB + 1, lane)]
        for i in range(2):
            mb1 = S[_at(_R_MB11, lane)] if i == 0 else S[_at(_R_MB21, lane)]
            mb2 = S[_at(_R_MB12, lane)] if i == 0 else S[_at(_R_MB22, lane)]
            tau = 0.0 + mb1 * v1 + mb2 * v2 + S[_at(_R_HHAT + i, lane)]
            S[_at(_R_TAU + i, lane)] = LW.clamp(tau, S[_at(_R_TMAX + i, lane)])
    for i in range(2):
        for r in range(L - 1, 0, -1):
            for lane in range(nl):
                tau_hist[(r * 2 + i) * LANES + lane] = tau_hist[((r - 1) * 2 + i) * LANES + lane]
        for lane in range(nl):
            tau_hist[i * LANES + lane] = S[_at(_R_TAU + i, lane)]
            S[_at(_R_QPREV + i, lane)] = S[_at(_R_QM + i, lane)]
            S[_at(_R_DQPREV + i, lane)] = S[_at(_R_W + i, lane)]


@njit(cache=True)
def _accumulate(S, nl, macc, wacc, k, t, dt, rq1, rq2, after_lo, wbounds, law):
    """This sample's contribution to each lane's metric accumulators, as ``_loop.simulate_run_fx``
    (index ``(row * 2 + i) * LANES + lane`` of ``macc``, ``((w * 2 + c) * 2 + i) * LANES +
    lane`` of ``wacc``); ``law`` the run's ``LAW_*`` (the Lyapunov hypothesis's gain)."""
    period = t - (k - 1) * dt
    t_prev = (k - 1) * dt
    after = t >= after_lo
    for i in range(2):
        rq = rq1 if i == 0 else rq2
        for lane in range(nl):
            tau = S[_at(_R_TAU + i, lane)]
            mb1 = S[_at(_R_MB11, lane)] if i == 0 else S[_at(_R_MB21, lane)]
            mb2 = S[_at(_R_MB12, lane)] if i == 0 else S[_at(_R_MB22, lane)]
            # The true lumped dynamics of eq. (3) at the instant the new torque acts.
            h_true = tau - (0.0 + mb1 * S[_at(_R_A01, lane)] + mb2 * S[_at(_R_A02, lane)])
            e = rq - S[_at(_R_X1 + i, lane)]
            SP.accumulate_sample(macc, i * LANES + lane, 2 * LANES, k, period, t_prev, after,
                                 e, tau, h_true - S[_at(_R_HHAT + i, lane)],
                                 S[_at(_R_KOUT + i, lane)])
        # The windows hold for every lane or none (one time grid): a loop of their own, so
        # that the loop above has no inner loop and stays packed.
        for w in range(wbounds.shape[0]):
            if t >= wbounds[w, 0] and t <= wbounds[w, 1]:
                for lane in range(nl):
                    e = rq - S[_at(_R_X1 + i, lane)]
                    wacc[((w * 2) * 2 + i) * LANES + lane] += e * e
                    wacc[((w * 2 + 1) * 2 + i) * LANES + lane] += 1.0
    # The Lyapunov hypothesis (sampled.accumulate_lyapunov): delta = M_bar^-1 (h - h_hat)
    # couples the joints, so after both joints' h - h_hat, with the operations of the serial
    # loop (sampled.lyapunov_delta, metrics.tde_inverse).
    for lane in range(nl):
        m11, m12 = S[_at(_R_MB11, lane)], S[_at(_R_MB12, lane)]
        m21, m22 = S[_at(_R_MB21, lane)], S[_at(_R_MB22, lane)]
        a1, a2 = S[_at(_R_A01, lane)], S[_at(_R_A02, lane)]
        dh1 = S[_at(_R_TAU, lane)] - (0.0 + m11 * a1 + m12 * a2) - S[_at(_R_HHAT, lane)]
        dh2 = S[_at(_R_TAU + 1, lane)] - (0.0 + m21 * a1 + m22 * a2) - S[_at(_R_HHAT + 1, lane)]
        diagonal = (m12 == 0.0) & (m21 == 0.0)
        i11, i12, i21, i22 = inverse2(m11, m12, m21, m22)
        d1 = dh1 / m11 if diagonal else 0.0 + i11 * dh1 + i12 * dh2
        d2 = dh2 / m22 if diagonal else 0.0 + i21 * dh1 + i22 * dh2
        SP.accumulate_lyapunov(macc, lane, 2 * LANES, d1, SP.lyapunov_gain(
            law, S[_at(_R_KMIN, lane)], S[_at(_R_RHO2, lane)]))
        SP.accumulate_lyapunov(macc, LANES + lane, 2 * LANES, d2, SP.lyapunov_gain(
            law, S[_at(_R_KMIN + 1, lane)], S[_at(_R_RHO2 + 1, lane)]))


@njit(cache=True)
def _finish_lane(macc, wacc, lane, n_done, dt, metrics_out, wmetrics_out):
    """The lane's accumulators into the serial layout, finished by ``_loop.finish_metrics``."""
    n_win = wmetrics_out.shape[0]
    m = np.empty((LP.N_ACC, 2))
    w = np.empty((n_win, 2, 2))
    for i in range(2):
        for row in range(LP.N_ACC):
            m[row, i] = macc[(row * 2 + i) * LANES + lane]
        for j in range(n_win):
            for c in range(2):
                w[j, c, i] = wacc[((j * 2 + c) * 2 + i) * LANES + lane]
    LP.finish_metrics(m, w, n_done, dt, metrics_out, wmetrics_out)


@njit(cache=True)
def _run_block(nl, runs, n_real, icfg, p_all, q0_all, dq0_all, fcfg_all, gains_all, M_bar_all,
               ref, dt, substeps, d_amp, d_omega, d_phase, noise_all, vel_mode, bounds,
               wbounds, metrics_out, wmetrics_out, status_out, value_out, n_done_out):
    """Simulate the runs ``runs[:n_real]`` (``runs`` has LANES entries; the rest pad the block)
    in lanes; arguments and outputs as :func:`lanes_kernel`."""
    law = icfg[0]
    sign_switch = icfg[1] == CK.SWITCH_SIGN
    L = icfg[2]
    n_samples = ref.shape[0]
    n_sines = d_amp.shape[1]
    use_dq = vel_mode != LP.VEL_DIFFERENCE
    n_win = wbounds.shape[0]
    h = dt / substeps
    after_lo = LP.SETTLE_TIME - 1e-9 * max(1.0, LP.SETTLE_TIME)

    S = np.zeros(_N_ROWS * LANES)
    acc_hist = np.zeros(L * 2 * LANES)
    tau_hist = np.zeros(L * 2 * LANES)
    macc = np.zeros(LP.N_ACC * 2 * LANES)
    wacc = np.zeros(n_win * 2 * 2 * LANES)
    done = np.zeros(LANES, dtype=np.bool_)
    _load_block(S, runs, p_all, fcfg_all, gains_all, M_bar_all, d_amp, d_omega, d_phase)
    _start_block(S, nl, runs, n_real, q0_all, dq0_all, noise_all, gains_all, macc, done)
    n_alive = n_real
    all_shared = True
    for lane in range(nl):
        all_shared = all_shared and S[_at(_R_DSH, lane)] != 0.0
    out = (metrics_out, wmetrics_out, status_out, value_out, n_done_out)

    for k in range(n_samples):
        t = k * dt
        rq1, rq2 = ref[k, 0, 0], ref[k, 0, 1]
        _measure(S, nl, runs, noise_all, k, vel_mode, dt)
        _controller(S, nl, acc_hist, tau_hist, law, sign_switch, L, use_dq, k == 0, rq1, rq2,
                    ref[k, 1, 0], ref[k, 1, 1], ref[k, 2, 0], ref[k, 2, 1])
        _start_accel(S, nl, t, n_sines, all_shared)
        _accumulate(S, nl, macc, wacc, k, t, dt, rq1, rq2, after_lo, wbounds, law)
        n_alive -= _check_before(S, runs, n_real, done, k, bounds, macc, wacc, dt, q0_all,
                                 dq0_all, out)
        if n_alive == 0 or k == n_samples - 1:
            break
        _integrate(S, nl, done, t, h, substeps, n_sines, all_shared)
        n_alive -= _check_after(S, runs, n_real, done, k, bounds, macc, wacc, dt, q0_all,
                                dq0_all, out)
        if n_alive == 0:
            break

    for lane in range(n_real):
        if not done[lane]:
            r = runs[lane]
            _finish_lane(macc, wacc, lane, n_samples, dt, metrics_out[r], wmetrics_out[r])
            status_out[r, 0] = LP.OK
            status_out[r, 1] = -1
            status_out[r, 2] = -1
            value_out[r] = 0.0
            n_done_out[r] = n_samples


@njit(cache=True, inline="always")
def _start_block(S, nl, runs, n_real, q0_all, dq0_all, noise_all, gains_all, macc, done):
    """Each lane's initial state, the controller's start-up (``CK.reset_state``:
    ``q(-1) = q(0)`` as measured, ``K_hat(0) = K0``) and its accumulators."""
    has_noise = noise_all.shape[1] > 0
    for lane in range(nl):
        r = runs[lane]
        done[lane] = lane >= n_real  # padding lanes are never reported
        for i in range(2):
            S[_at(_R_X1 + i, lane)] = q0_all[r, i]
            S[_at(_R_V1 + i, lane)] = dq0_all[r, i]
            S[_at(_R_QCLEAN + i, lane)] = q0_all[r, i]
            S[_at(_R_QPREV + i, lane)] = q0_all[r, i] + (noise_all[r, 0, i] if has_noise
                                                         else 0.0)
            S[_at(_R_KHAT + i, lane)] = gains_all[r, CK.G_K0, i]
            macc[(LP.A_K_MAX * 2 + i) * LANES + lane] = -np.inf


@njit(cache=True, inline="always")
def _measure(S, nl, runs, noise_all, k, vel_mode, dt):
    """The measurement of sample ``k`` (noise, velocity source), as ``sampled.measure``."""
    has_noise = noise_all.shape[1] > 0
    for lane in range(nl):
        r = runs[lane]
        for i in range(2):
            x = S[_at(_R_X1 + i, lane)]
            S[_at(_R_QM + i, lane)] = x + (noise_all[r, k, i] if has_noise else 0.0)
            if vel_mode == LP.VEL_MEASURED:
                S[_at(_R_DQM + i, lane)] = S[_at(_R_V1 + i, lane)]
            elif vel_mode == LP.VEL_CLEAN_DIFFERENCE:
                S[_at(_R_DQM + i, lane)] = (x - S[_at(_R_QCLEAN + i, lane)]) / dt
            S[_at(_R_QCLEAN + i, lane)] = x


@njit(cache=True, inline="always")
def _copy_state_to_stage(S, nl):
    """The stage input is the state itself (rows PX, PV)."""
    for lane in range(nl):
        S[_at(_R_PX1, lane)] = S[_at(_R_X1, lane)]
        S[_at(_R_PX2, lane)] = S[_at(_R_X2, lane)]
        S[_at(_R_PV1, lane)] = S[_at(_R_V1, lane)]
        S[_at(_R_PV2, lane)] = S[_at(_R_V2, lane)]


@njit(cache=True, inline="always")
def _start_accel(S, nl, t, n_sines, all_shared):
    """``ddq`` at ``t_k`` under the new torque (rows A01, A02 and its solve's success OK0): the
    first RK4 slope and the logged ``h``."""
    _copy_state_to_stage(S, nl)
    _disturbance(S, nl, t, n_sines, all_shared)
    _accel(S, nl, t)
    for lane in range(nl):
        S[_at(_R_A01, lane)] = S[_at(_R_ACC1, lane)]
        S[_at(_R_A02, lane)] = S[_at(_R_ACC2, lane)]
        S[_at(_R_OK0, lane)] = S[_at(_R_OK, lane)]


@njit(cache=True, inline="always")
def _check_before(S, runs, n_real, done, k, bounds, macc, wacc, dt, q0_all, dq0_all, out):
    """The serial loop's checks before integrating, in its order: the torque bound, then the
    solve at ``t_k``. Stops the lanes that fail; returns how many."""
    stopped = 0
    for lane in range(n_real):
        if done[lane]:
            continue
        code, joint, value = LP.OK, -1, 0.0
        for i in range(2):
            tau = S[_at(_R_TAU + i, lane)]
            if not np.isfinite(tau) or abs(tau) > bounds[2]:
                code, joint, value = LP.TORQUE_BOUND, i, tau
                break
        if code == LP.OK and S[_at(_R_OK0, lane)] == 0.0:
            code = LP.SINGULAR_MASS
        if code != LP.OK:
            _stop_lane(S, runs, lane, done, code, k, joint, value, k + 1, macc, wacc, dt,
                       q0_all, dq0_all, *out)
            stopped += 1
    return stopped


@njit(cache=True, inline="always")
def _integrate(S, nl, done, t, h, substeps, n_sines, all_shared):
    """RK4 over the sample (:func:`tdcontrol.plants.rk4.rk4_steps` on the rows of the scratch:
    a "vector" is the first of two rows, joint 1 and joint 2), the torque held; a lane whose
    solve fails stops after that substep (the serial loop's break), so it is frozen by a
    select. Slopes: velocities in rows KV + 2 j, accelerations in KA + 2 j (stage j); the
    first stage's velocity is the state's own."""
    for lane in range(nl):
        S[_at(_R_LIVE, lane)] = 0.0 if done[lane] else 1.0
        S[_at(_R_OKSUB, lane)] = 1.0
        # ddq(t_k) into the first slope's rows, so that every stage reads constant rows.
        S[_at(_R_KA, lane)] = S[_at(_R_A01, lane)]
        S[_at(_R_KA + 1, lane)] = S[_at(_R_A02, lane)]
    ctx = (S, nl, n_sines, all_shared)
    buf = (_R_KA, _R_KA + 2, _R_KA + 4, _R_KA + 6, _R_KV + 2, _R_KV + 4, _R_KV + 6, _R_PX1)
    rk4_steps(_rows_point, _rows_combine, _rows_accel, _rows_disturbance, _rows_carry_on, ctx, t,
              h, substeps, _R_X1, _R_V1, _R_KA, buf)


@njit(cache=True, inline="always")
def _rows_point(ctx, x, c, slope, out):
    """rk4_steps' ``point`` on rows: ``out = x + c slope`` for both joints of every lane."""
    S, nl = ctx[0], ctx[1]
    for lane in range(nl):
        S[_at(out, lane)] = rk4_point(S[_at(x, lane)], c, S[_at(slope, lane)])
        S[_at(out + 1, lane)] = rk4_point(S[_at(x + 1, lane)], c, S[_at(slope + 1, lane)])
    return out


@njit(cache=True, inline="always")
def _rows_combine(ctx, x, sixth, k1, k2, k3, k4):
    """rk4_steps' ``combine`` on rows, in place, for the lanes still live."""
    S, nl = ctx[0], ctx[1]
    for lane in range(nl):
        live = S[_at(_R_LIVE, lane)] != 0.0
        for i in range(2):
            old = S[_at(x + i, lane)]
            new = rk4_combine(old, sixth, S[_at(k1 + i, lane)], S[_at(k2 + i, lane)],
                              S[_at(k3 + i, lane)], S[_at(k4 + i, lane)])
            S[_at(x + i, lane)] = new if live else old
    return x


@njit(cache=True, inline="always")
def _rows_disturbance(ctx, t, sub, j):
    """rk4_steps' ``disturbance``: :func:`_disturbance` into rows D1, D2."""
    S, nl, n_sines, all_shared = ctx
    _disturbance(S, nl, t, n_sines, all_shared)
    return 0


@njit(cache=True, inline="always")
def _rows_accel(ctx, t, x, v, d, out):
    """rk4_steps' ``accel`` on rows: the stage input into rows PX, PV, :func:`_accel`, its
    result into rows ``out`` and its success folded into row OKSUB (per lane; the scalar
    ``ok`` returned stays True, :func:`_rows_carry_on` reads the lanes)."""
    S, nl = ctx[0], ctx[1]
    for lane in range(nl):
        S[_at(_R_PX1, lane)] = S[_at(x, lane)]
        S[_at(_R_PX2, lane)] = S[_at(x + 1, lane)]
        S[_at(_R_PV1, lane)] = S[_at(v, lane)]
        S[_at(_R_PV2, lane)] = S[_at(v + 1, lane)]
    _accel(S, nl, t)
    for lane in range(nl):
        S[_at(out, lane)] = S[_at(_R_ACC1, lane)]
        S[_at(out + 1, lane)] = S[_at(_R_ACC2, lane)]
        S[_at(_R_OKSUB, lane)] = S[_at(_R_OKSUB, lane)] * S[_at(_R_OK, lane)]
    return True, out


@njit(cache=True, inline="always")
def _rows_carry_on(ctx, ok, q, dq):
    """After a substep: a lane whose stages did not all solve stops; go on while one is live."""
    S, nl = ctx[0], ctx[1]
    n_live = 0.0
    for lane in range(nl):
        still = S[_at(_R_LIVE, lane)] != 0.0 and S[_at(_R_OKSUB, lane)] != 0.0
        S[_at(_R_LIVE, lane)] = 1.0 if still else 0.0
        S[_at(_R_OKSUB, lane)] = 1.0
        n_live += S[_at(_R_LIVE, lane)]
    return n_live != 0.0


@njit(cache=True, inline="always")
def _check_after(S, runs, n_real, done, k, bounds, macc, wacc, dt, q0_all, dq0_all, out):
    """The serial loop's checks after integrating, in its order (``_loop`` and
    ``sampled.check_state``). Stops the lanes that fail; returns how many."""
    stopped = 0
    for lane in range(n_real):
        if done[lane]:
            continue
        x1, x2 = S[_at(_R_X1, lane)], S[_at(_R_X2, lane)]
        v1, v2 = S[_at(_R_V1, lane)], S[_at(_R_V2, lane)]
        finite = np.isfinite(x1) and np.isfinite(x2) and np.isfinite(v1) and np.isfinite(v2)
        code, joint, value = LP.OK, -1, 0.0
        if S[_at(_R_LIVE, lane)] == 0.0 and finite:
            code = LP.SINGULAR_MASS
        elif not finite:
            code = LP.NONFINITE_STATE
            joint = 0 if not (np.isfinite(x1) and np.isfinite(v1)) else 1
            x = x1 if joint == 0 else x2
            v = v1 if joint == 0 else v2
            value = x if not np.isfinite(x) else v
        else:
            for i, x in enumerate((x1, x2)):
                if abs(x) > bounds[0]:
                    code, joint, value = LP.POSITION_BOUND, i, x
                    break
            if code == LP.OK:
                for i, v in enumerate((v1, v2)):
                    if abs(v) > bounds[1]:
                        code, joint, value = LP.VELOCITY_BOUND, i, v
                        break
        if code != LP.OK:
            _stop_lane(S, runs, lane, done, code, k + 1, joint, value, k + 1, macc, wacc, dt,
                       q0_all, dq0_all, *out)
            stopped += 1
    return stopped


@njit(cache=True)
def _stop_lane(S, runs, lane, done, code, sample, joint, value, n_done, macc, wacc, dt, q0_all,
               dq0_all, metrics_out, wmetrics_out, status_out, value_out, n_done_out):
    """Report a lane whose run stopped (its metrics over the ``n_done`` samples kept) and park
    it at its initial state, so the block's remaining work on it stays finite."""
    r = runs[lane]
    _finish_lane(macc, wacc, lane, n_done, dt, metrics_out[r], wmetrics_out[r])
    status_out[r, 0] = code
    status_out[r, 1] = sample
    status_out[r, 2] = joint
    value_out[r] = value
    n_done_out[r] = n_done
    done[lane] = True
    for i in range(2):
        S[_at(_R_X1 + i, lane)] = q0_all[r, i]
        S[_at(_R_V1 + i, lane)] = dq0_all[r, i]


@njit(cache=True, parallel=True)
def lanes_kernel(n_lanes, icfg, p_all, q0_all, dq0_all, fcfg_all, gains_all, M_bar_all,
                 ref, dt, substeps, d_amp, d_omega, d_phase, noise_all, vel_mode, bounds, wbounds,
                 metrics_out, wmetrics_out, status_out, value_out, n_done_out):
    """Run ``p_all.shape[0]`` two-link simulations in blocks of LANES, blocks in parallel.

    ``n_lanes`` is LANES, passed at run time: with a trip count the compiler does not know it
    keeps the lane loops as loops and vectorises them (numba does not run LLVM's SLP
    vectoriser, which would be needed once a constant-count loop is unrolled).

    Arguments as ``batch._batch_kernel`` (the per-run arrays with the run first; ``d_amp``,
    ``d_omega``, ``d_phase`` of shape (R, 0 or 1, 2): no sine or one), restricted to what
    :func:`qualifies` accepts. Outputs ``metrics_out`` (R, N_METRICS, 2), ``wmetrics_out``
    (R, W, 2), ``status_out`` (R, 3), ``value_out`` (R,), ``n_done_out`` (R,).
    """
    n_runs = p_all.shape[0]
    n_blocks = (n_runs + LANES - 1) // LANES
    for b in prange(n_blocks):
        lo = b * LANES
        n_real = min(LANES, n_runs - lo)
        runs = np.empty(LANES, dtype=np.int64)
        for lane in range(LANES):
            runs[lane] = lo + lane if lane < n_real else lo
        _run_block(n_lanes, runs, n_real, icfg, p_all, q0_all, dq0_all, fcfg_all, gains_all,
                   M_bar_all, ref, dt, substeps, d_amp, d_omega, d_phase, noise_all, vel_mode,
                   bounds, wbounds, metrics_out, wmetrics_out, status_out, value_out, n_done_out)


def qualifies(kind, n, icfg, gains, d_amp, d_step_t, d_table, meas_delay, act_delay,
              n_series) -> str:
    """Why a batch cannot run in lanes, or ``""`` if it can: the two-link arm, a TDC-family
    law without wrapped joints, with backward differences and the plain TDE, at most one
    disturbance sine and no delays nor series."""
    if kind != PK.KIND_TWO_LINK or n != 2:
        return "the lanes run the two-link arm only"
    if icfg[0] not in (CK.LAW_TDC, CK.LAW_NTSM, CK.LAW_CNTSM, CK.LAW_ANTSM):
        return "the lanes run the TDC family of laws only (not computed torque)"
    if np.any(gains[:, CK.G_WRAP, :] != 0.0):
        return "the lanes do not wrap continuous joints"
    if icfg[CK.IC_VELOCITY] != 0 or icfg[CK.IC_FILTERED_TDE] != 0:
        return ("the lanes take backward differences and the plain TDE only (the controller's "
                "velocity= estimator and filtered_tde run in the per-run path)")
    if d_amp.shape[1] > 1 or d_step_t.shape[1] > 0 or d_table.shape[0] > 0:
        return "the lanes take a disturbance of at most one sine term"
    if meas_delay or act_delay:
        return "the lanes take no measurement or actuation delay"
    if n_series:
        return "the lanes keep metrics only (series= needs the per-run path)"
    return ""
