"""The compiled sample of the model-free task-space controllers (:mod:`.task_space`).

One call of :func:`task_step` does what ``TaskSpaceController._step_python`` does in Python,
operation for operation:

1. the velocity estimate ``dq`` of the joint kernel (:func:`.kernels.velocity_estimate`);
2. the kinematics at ``(q, dq)``, through the address of a compiled kinematics
   (:meth:`tdcontrol.kinematics.Kinematics.compiled_handles`: the two-link arm's closed form,
   or MuJoCo's own C functions on the kinematics' private ``MjData``);
3. the task error ``e = x_d - x`` [m] on the tracked axes, ``de = dx_d - J dq`` [m/s], and with
   an orientation target ``e_R = log(R_d R^T)`` [rad]
   (:func:`~tdcontrol.kinematics.rotation_error_flat`), ``de_R = -J_r dq`` [rad/s];
4. the law, :func:`.laws.task_bracket` (the same compiled definition the Python path calls):
   ``ddx*`` [m/s^2], ``s`` (eq. 7) and eq. (10)'s gain of the next sample;
5. the damped least-squares resolution
   ``ddq* = J+ (ddx* - dJ dq) + ddq_0 - J+ (J ddq_0)`` [rad/s^2] with
   ``J+ = J^T (J J^T + lambda^2 I)^-1``, computed as ``(A^-1 J)^T`` by a Cholesky
   factorisation of ``A = J J^T + lambda^2 I`` (symmetric positive definite for
   ``lambda > 0``) and one solve per column of ``J``, never an inverse, and the posture task
   ``ddq_0 = posture_kp (q_p - q) - posture_kd dq``;
6. the joint kernel, :func:`.kernels.step_packed` (TDE, torque limit, bad measurements, the
   undo of a step whose result is not finite), fed ``(q, dq, ddq*)`` as its reference with zero
   joint gains, so ``tau = M_bar ddq* + h_hat`` (eq. 4).

The only differences from the Python path are in rounding: Cholesky rather than LAPACK's LU for
the solves, and plain loops rather than BLAS for the small products (see the tests for the
agreement measured).

The controller keeps everything in two flat buffers besides the joint kernel's ``ibuf`` and
``fbuf``: ``tib`` (int64: the ``TI_*`` entries, the offsets ``TO_*`` into ``tfb`` and the
kinematics' integers) and ``tfb`` (float64: gains, posture, task state, scratch, the
kinematics' floats); its task-space attributes are views of ``tfb``, so the Python path and
this one share one state. A call from Python then passes eight arguments, and
:func:`task_entry` skips numba's dispatcher (its typing of the arguments cost more than the
sample itself).
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from .. import kinematics as KN
from .._linalg import cholesky_factor, cholesky_substitute
from . import kernels as K
from . import laws as LW

__all__ = ["task_step", "task_entry", "task_buffers", "TASK_BAD_REF", "TASK_NOT_FINITE"]

#: Return codes of :func:`task_step` besides :func:`.kernels.step_packed`'s: the task reference
#: is not finite (``on_bad_measurement="raise"``), or finite inputs drove the task law out of
#: floating-point range (likewise); nothing changed in either case.
TASK_BAD_REF = 10
TASK_NOT_FINITE = 11

# Entries of ``tib``: the task law (LW.LAW_*), its sgn switching, m, the number of tracked
# position axes and the axes (3 entries), whether an orientation is tracked, whether the law
# has K_hat and adapts it, the kinematics' function address and the offsets of its integers
# (in tib) and floats (in tfb).
TI_LAW, TI_SIGN, TI_M, TI_NAX, TI_AX = 0, 1, 2, 3, 4
TI_ORIENT, TI_HAS_K, TI_ADAPTIVE, TI_KIN_ADDR, TI_KIN_INTS, TI_KIN_FLOATS = 7, 8, 9, 10, 11, 12
N_TI = 13

#: The regions of ``tfb`` in order, with their sizes for ``n`` joints and ``m`` task
#: coordinates; ``tib[N_TI + i]`` is where region ``i`` starts (``TO_*`` below).
_REGIONS = (
    ("damping", lambda n, m: 1),
    ("gains", lambda n, m: LW.NG * m),
    ("posture_kp", lambda n, m: n), ("posture_kd", lambda n, m: n),
    ("q_posture", lambda n, m: n), ("R_d", lambda n, m: 9),
    ("x", lambda n, m: 3), ("x_d", lambda n, m: 3),
    ("x_last", lambda n, m: 3), ("x_d_last", lambda n, m: 3),
    ("s_task", lambda n, m: m), ("K_task", lambda n, m: m), ("K_next", lambda n, m: m),
    ("K_candidate", lambda n, m: m), ("no_K", lambda n, m: m),
    ("v", lambda n, m: m), ("s", lambda n, m: m),
    ("e", lambda n, m: m), ("de", lambda n, m: m), ("dd", lambda n, m: m),
    ("drift", lambda n, m: m), ("r", lambda n, m: m), ("Jq0", lambda n, m: m),
    ("J", lambda n, m: m * n), ("J_pinv", lambda n, m: n * m), ("A", lambda n, m: m * m),
    ("col", lambda n, m: m), ("sol", lambda n, m: m),
    ("q", lambda n, m: n), ("dq_est", lambda n, m: n), ("ddq0", lambda n, m: n),
    ("ddq", lambda n, m: n), ("joint_ref", lambda n, m: 3 * n),
    ("kin_out", lambda n, m: 18 + 12 * n),
)
(TO_DAMPING, TO_GAINS, TO_PKP, TO_PKD, TO_QP, TO_RD, TO_X, TO_XD, TO_XLAST, TO_XDLAST,
 TO_S_TASK, TO_K_TASK, TO_K_NEXT, TO_K_CAND, TO_NO_K, TO_V, TO_S, TO_E, TO_DE, TO_DD, TO_DRIFT,
 TO_R, TO_JQ0, TO_J, TO_PINV, TO_A, TO_COL, TO_SOL, TO_Q, TO_DQ, TO_DDQ0, TO_DDQ, TO_JREF,
 TO_KOUT) = range(N_TI, N_TI + len(_REGIONS))
#: Where the kinematics' floats start (after the regions).
TO_END = N_TI + len(_REGIONS)


def task_buffers(n: int, m: int, kin_ints: np.ndarray, kin_floats: np.ndarray):
    """``(tib, tfb, regions)`` for ``n`` joints and ``m`` task coordinates, the kinematics'
    integers and floats copied in; ``regions`` maps each region's name to ``(start, size)`` in
    ``tfb`` (the controller's views). ``tfb`` starts zeroed; the caller fills the constants."""
    starts, pos = [], 0
    regions = {}
    for name, size in _REGIONS:
        starts.append(pos)
        regions[name] = (pos, size(n, m))
        pos += size(n, m)
    kin_ints = np.asarray(kin_ints, dtype=np.int64).ravel()
    kin_floats = np.asarray(kin_floats, dtype=np.float64).ravel()
    tib = np.zeros(TO_END + 1 + kin_ints.size, dtype=np.int64)
    tib[N_TI:N_TI + len(starts)] = starts
    tib[TO_END] = pos
    tib[TO_END + 1:] = kin_ints
    tib[TI_KIN_INTS] = TO_END + 1
    tib[TI_KIN_FLOATS] = pos
    tfb = np.zeros(pos + max(kin_floats.size, 1))
    tfb[pos:pos + kin_floats.size] = kin_floats
    return tib, tfb, regions


@intrinsic
def _call_kinematics(typingctx, address, ints, i_off, floats, f_off, q_off, dq_off, n, flags,
                     o_off):
    """Call the compiled kinematics at ``address``
    (:data:`~tdcontrol.kinematics.KINEMATICS_SIGNATURE`) with pointers to ``ints[i_off]``,
    ``floats[f_off]``, ``floats[q_off]`` (q), ``floats[dq_off]`` (dq) and ``floats[o_off]``
    (its output); both arrays C-contiguous."""
    sig = types.void(address, ints, i_off, floats, f_off, q_off, dq_off, n, flags, o_off)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        addr, ib, io, fb, fo, qo, dqo, a_n, a_flags, oo = args
        ia = context.make_array(signature.args[1])(context, builder, ib)
        fa = context.make_array(signature.args[3])(context, builder, fb)
        i64, dbl = ir.IntType(64), ir.DoubleType()
        fnty = ir.FunctionType(ir.VoidType(), [i64.as_pointer(), dbl.as_pointer(),
                                               dbl.as_pointer(), dbl.as_pointer(), i64, i64,
                                               dbl.as_pointer()])
        fn = builder.inttoptr(addr, fnty.as_pointer())
        builder.call(fn, [builder.gep(ia.data, [io]), builder.gep(fa.data, [fo]),
                          builder.gep(fa.data, [qo]), builder.gep(fa.data, [dqo]), a_n, a_flags,
                          builder.gep(fa.data, [oo])])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, inline="always")
def _all_finite(x, o, size):
    for i in range(o, o + size):
        if not np.isfinite(x[i]):
            return False
    return True


@njit(cache=True, inline="always")
def _task_state(tib, tfb, n, m, xref):
    """Kinematics at ``(q, dq)`` (rows ``q`` and ``dq_est`` of ``tfb``), then the task error
    ``e``, its rate ``de``, the reference acceleration ``dd``, the task Jacobian ``J`` (m, n)
    and the drift ``dJ dq`` into their regions; ``x`` and ``x_d`` kept for the log."""
    orient = tib[TI_ORIENT] != 0
    o_out = tib[TO_KOUT]
    _call_kinematics(tib[TI_KIN_ADDR], tib, tib[TI_KIN_INTS], tfb, tib[TI_KIN_FLOATS],
                     tib[TO_Q], tib[TO_DQ], n, KN.KIN_ORIENTATION if orient else 0, o_out)
    jp, jr, dp, dr, scratch, size = KN.out_layout(n)
    o_dq = tib[TO_DQ]
    o_e, o_de, o_dd, o_drift, o_J = tib[TO_E], tib[TO_DE], tib[TO_DD], tib[TO_DRIFT], tib[TO_J]
    for i in range(3):
        tfb[tib[TO_X] + i] = tfb[o_out + KN.OUT_X + i]
        tfb[tib[TO_XD] + i] = xref[0, i]
    n_ax = tib[TI_NAX]
    for r in range(n_ax):
        ax = tib[TI_AX + r]
        rate = 0.0
        for j in range(n):
            rate += tfb[o_out + jp + ax * n + j] * tfb[o_dq + j]
        tfb[o_e + r] = xref[0, ax] - tfb[o_out + KN.OUT_X + ax]
        tfb[o_de + r] = xref[1, ax] - rate
        tfb[o_dd + r] = xref[2, ax]
        for j in range(n):
            tfb[o_J + r * n + j] = tfb[o_out + jp + ax * n + j]
        tfb[o_drift + r] = tfb[o_out + dp + ax]
    if orient:
        KN.rotation_error_flat(tfb, tib[TO_RD], tfb, o_out + KN.OUT_R, tfb, o_e + n_ax)
        for k in range(3):
            r = n_ax + k
            rate = 0.0
            for j in range(n):
                rate += tfb[o_out + jr + k * n + j] * tfb[o_dq + j]
            tfb[o_de + r] = -rate
            tfb[o_dd + r] = 0.0
            for j in range(n):
                tfb[o_J + r * n + j] = tfb[o_out + jr + k * n + j]
            tfb[o_drift + r] = tfb[o_out + dr + k]


@njit(cache=True, inline="always")
def _resolve(tib, tfb, n, m):
    """``ddq* = J+ (ddx* - dJ dq) + ddq_0 - J+ (J ddq_0)`` into region ``ddq``, with
    ``J+ = (A^-1 J)^T``, ``A = J J^T + lambda^2 I`` (module docstring); NaN if ``A`` is not
    positive definite."""
    J = tfb[tib[TO_J]:tib[TO_J] + m * n].reshape((m, n))
    Jp = tfb[tib[TO_PINV]:tib[TO_PINV] + n * m].reshape((n, m))
    A = tfb[tib[TO_A]:tib[TO_A] + m * m].reshape((m, m))
    col = tfb[tib[TO_COL]:tib[TO_COL] + m]
    sol = tfb[tib[TO_SOL]:tib[TO_SOL] + m]
    lam = tfb[tib[TO_DAMPING]]
    lam2 = lam * lam
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += J[i, k] * J[j, k]
            A[i, j] = acc + (lam2 if i == j else 0.0)
    ok = cholesky_factor(A, m)
    for k in range(n):  # column k of A^-1 J is row k of J+
        for i in range(m):
            col[i] = J[i, k]
        if ok:
            cholesky_substitute(A, m, col, sol)
        for i in range(m):
            Jp[k, i] = sol[i] if ok else np.nan
    o_q, o_dq, o_0 = tib[TO_Q], tib[TO_DQ], tib[TO_DDQ0]
    o_kp, o_kd, o_qp = tib[TO_PKP], tib[TO_PKD], tib[TO_QP]
    for i in range(n):
        tfb[o_0 + i] = (tfb[o_kp + i] * (tfb[o_qp + i] - tfb[o_q + i])
                        - tfb[o_kd + i] * tfb[o_dq + i])
    o_r, o_j0, o_v, o_drift = tib[TO_R], tib[TO_JQ0], tib[TO_V], tib[TO_DRIFT]
    for i in range(m):
        tfb[o_r + i] = tfb[o_v + i] - tfb[o_drift + i]
        acc = 0.0
        for j in range(n):
            acc += J[i, j] * tfb[o_0 + j]
        tfb[o_j0 + i] = acc
    o_ddq = tib[TO_DDQ]
    for i in range(n):
        w1 = 0.0
        w2 = 0.0
        for j in range(m):
            w1 += Jp[i, j] * tfb[o_r + j]
        for j in range(m):
            w2 += Jp[i, j] * tfb[o_j0 + j]
        tfb[o_ddq + i] = w1 + tfb[o_0 + i] - w2


@njit(cache=True)
def task_step(ibuf, fbuf, tib, tfb, q, dq, use_dq, xref):
    """One sample of a model-free task-space controller (module docstring).

    Args:
        ibuf, fbuf: the joint kernel's packed buffers (:func:`.kernels.step_packed`).
        tib, tfb: the task-space buffers (:func:`task_buffers`).
        q: measured position [rad], shape (n,). dq: measured velocity [rad/s], read only when
            ``use_dq`` (else backward differences of ``q``).
        xref: the task reference rows ``x_d, dx_d, ddx_d`` [m], [m/s], [m/s^2], shape (3, 3).

    Returns:
        :func:`.kernels.step_packed`'s code, or :data:`TASK_BAD_REF` / :data:`TASK_NOT_FINITE`
        (nothing changed), or ``STEP_BAD_SHAPE``.
    """
    n = ibuf[K.IB_N]
    m = tib[TI_M]
    if q.shape[0] != n or (use_dq and dq.shape[0] != n) or xref.shape[0] != 3 \
            or xref.shape[1] != 3:
        return K.STEP_BAD_SHAPE
    hold = ibuf[3] == K.BAD_HOLD
    ref_ok = True
    for r in range(3):
        for i in range(3):
            if not np.isfinite(xref[r, i]):
                ref_ok = False
    if not ref_ok and not hold:
        return TASK_BAD_REF
    good = ref_ok
    for i in range(n):
        if not np.isfinite(q[i]) or (use_dq and not np.isfinite(dq[i])):
            good = False
    jref = tfb[tib[TO_JREF]:tib[TO_JREF] + 3 * n].reshape((3, n))
    if not ref_ok:
        for i in range(n):
            jref[2, i] = np.nan  # the kernel refuses (or holds) it untouched
    has_K = tib[TI_HAS_K] != 0
    o_qc, o_dq = tib[TO_Q], tib[TO_DQ]
    if good:
        for i in range(3):
            tfb[tib[TO_XLAST] + i] = tfb[tib[TO_X] + i]
            tfb[tib[TO_XDLAST] + i] = tfb[tib[TO_XD] + i]
        o = ibuf[K.IB_STATE]
        state = fbuf[o:o + ibuf[K.IB_STATE_ROWS] * n].reshape((ibuf[K.IB_STATE_ROWS], n))
        dq_est = tfb[o_dq:o_dq + n]
        K.velocity_estimate(state, q, dq, use_dq, fbuf[0], dq_est)
        for i in range(n):
            tfb[o_qc + i] = q[i]  # contiguous, for the kinematics
        _task_state(tib, tfb, n, m, xref)
        o_K = tib[TO_K_NEXT] if has_K else tib[TO_NO_K]
        LW.task_bracket(tib[TI_LAW], tib[TI_SIGN] != 0, fbuf[0],
                        tfb[tib[TO_GAINS]:tib[TO_GAINS] + LW.NG * m].reshape((LW.NG, m)),
                        tfb[tib[TO_E]:tib[TO_E] + m], tfb[tib[TO_DE]:tib[TO_DE] + m],
                        tfb[tib[TO_DD]:tib[TO_DD] + m], tfb[o_K:o_K + m],
                        tfb[tib[TO_V]:tib[TO_V] + m], tfb[tib[TO_S]:tib[TO_S] + m],
                        tfb[tib[TO_K_CAND]:tib[TO_K_CAND] + m])
        _resolve(tib, tfb, n, m)
        finite = (_all_finite(tfb, tib[TO_DDQ], n) and _all_finite(tfb, o_dq, n)
                  and (not has_K or _all_finite(tfb, tib[TO_K_CAND], m)))
        if not finite:
            # Finite inputs drove the task law out of range: refused as the joint kernel
            # refuses it, or held (x and x_d as they were).
            for i in range(3):
                tfb[tib[TO_X] + i] = tfb[tib[TO_XLAST] + i]
                tfb[tib[TO_XD] + i] = tfb[tib[TO_XDLAST] + i]
            if not hold:
                return TASK_NOT_FINITE
            good = False
            for i in range(n):
                jref[2, i] = np.nan
    if good:
        for i in range(n):
            jref[0, i] = q[i]
            jref[1, i] = tfb[o_dq + i]
            jref[2, i] = tfb[tib[TO_DDQ] + i]
    code = K.step_packed(ibuf, fbuf, q, dq, use_dq, jref)
    # Adapt only on a step the kernel took: a held or refused one leaves the task state alone.
    if good and code == K.STEP_OK:
        for i in range(m):
            tfb[tib[TO_S_TASK] + i] = tfb[tib[TO_S] + i]
        if has_K:
            for i in range(m):
                tfb[tib[TO_K_TASK] + i] = tfb[tib[TO_K_NEXT] + i]
            if tib[TI_ADAPTIVE] != 0:
                for i in range(m):
                    tfb[tib[TO_K_NEXT] + i] = tfb[tib[TO_K_CAND] + i]
    return code


def task_entry():
    """The compiled :func:`task_step` for C-contiguous buffers and strided ('A') ``q``,
    ``dq``, ``xref``, called directly (as :func:`.kernels.step_entry`: no dispatcher typing of
    eight arguments per call). None when the JIT is disabled."""
    compile_for = getattr(task_step, "compile", None)
    if compile_for is None:  # NUMBA_DISABLE_JIT
        return None
    i1 = types.Array(types.int64, 1, "C")
    f1 = types.Array(types.float64, 1, "C")
    sig = (i1, f1, i1, f1, types.Array(types.float64, 1, "A"),
           types.Array(types.float64, 1, "A"), types.boolean,
           types.Array(types.float64, 2, "A"))
    try:
        compile_for(sig)
        return task_step.overloads[sig].entry_point
    except (AttributeError, KeyError, TypeError):
        return None
