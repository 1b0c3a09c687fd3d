"""Compiled forward dynamics of the analytic plants, in the numba subset.

Every analytic plant is identified by an integer ``kind`` and a flat parameter vector ``p``,
so that one compiled simulation loop serves every plant (and a batch can vary ``p`` per run).
The dynamics are eq. (1) of the paper:

.. math:: M(q) \\ddot q + C(q, \\dot q) \\dot q + G(q) + F_r(\\dot q) + \\tau_d = \\tau
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from .. import _trig as TR
from .._linalg import cholesky_solve

KIND_TWO_LINK = 0
#: A plant of the user's own compiled functions (:class:`~tdcontrol.plants.NumbaPlant`): its
#: parameter vector starts with the addresses of two C callbacks (:data:`USER_TERMS_SIGNATURE`
#: and :data:`USER_FRICTION_SIGNATURE`), the user's parameters follow from ``P_USER0``. The
#: compiled loops call them through their addresses, so one compiled (and cached) loop serves
#: every such plant.
KIND_USER = -1
P_USER_TERMS, P_USER_FRICTION, P_USER0 = 0, 1, 2

_F8P = types.CPointer(types.float64)
#: ``terms(q, dq, p, n, n_p, M, b)``: writes ``M(q)`` (n x n, row-major) and ``C dq + G``.
USER_TERMS_SIGNATURE = types.void(_F8P, _F8P, _F8P, types.int64, types.int64, _F8P, _F8P)
#: ``friction(dq, p, n, n_p, out)``: writes ``Fr(dq)``.
USER_FRICTION_SIGNATURE = types.void(_F8P, _F8P, types.int64, types.int64, _F8P)

# Parameter vector of the two-link arm.
P_L1, P_L2, P_M1, P_M2, P_G = 0, 1, 2, 3, 4
P_FV1, P_FV2, P_FC1, P_FC2 = 5, 6, 7, 8
P_PAYLOAD, P_PAYLOAD_T = 9, 10  # point mass [kg] added at the tip from time [s] on
NP_TWO_LINK = 11


@njit(cache=True, forceinline=True)
def _sgn(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True, inline="always")
def two_link_terms_scalar(p, t, q1, q2, dq1, dq2):
    """``M(q)`` and ``C dq + G`` (no friction) of the 2-DOF arm (errata in docs/equations.md),
    on scalars.

    Point masses at the link tips, angles from the horizontal, gravity in the plane.

    .. math::
        M_{11} = l_2^2 m_2 + 2 l_1 l_2 m_2 \\cos q_2 + l_1^2 (m_1 + m_2),\\quad
        M_{12} = l_2^2 m_2 + l_1 l_2 m_2 \\cos q_2,\\quad M_{22} = l_2^2 m_2

    Scalars in and out so that the fused loop keeps the state in registers: a call that takes
    arrays costs an atomic reference-count update per array, more than the arithmetic here.
    The trigonometry is the simulator's own (:func:`tdcontrol._trig.arm_trig`), the same bits
    in every path, the SIMD lanes included.

    Args:
        p: parameters (``P_*`` layout). t: time [s] (payload switch).
        q1, q2 [rad], dq1, dq2 [rad/s]: the joint state.

    Returns:
        ``(M11, M12, M22, b1, b2)``: the symmetric mass matrix [kg m^2] and ``C dq + G`` [N m].
    """
    l1 = p[P_L1]
    l2 = p[P_L2]
    m1 = p[P_M1]
    m2 = p[P_M2]
    if t >= p[P_PAYLOAD_T]:
        m2 += p[P_PAYLOAD]
    g = p[P_G]
    c1, c2, s2, c12 = TR.arm_trig(q1, q2)
    M11 = l2 * l2 * m2 + 2.0 * l1 * l2 * m2 * c2 + l1 * l1 * (m1 + m2)
    M12 = l2 * l2 * m2 + l1 * l2 * m2 * c2
    M22 = l2 * l2 * m2
    hh = l1 * l2 * m2 * s2
    # C(q, dq) dq, erratum 3: the second row carries dq1^2.
    c_1 = -hh * dq2 * dq2 - 2.0 * hh * dq1 * dq2
    c_2 = hh * dq1 * dq1
    g12 = l2 * m2 * g * c12
    g_1 = g12 + (m1 + m2) * l1 * g * c1
    g_2 = g12
    return M11, M12, M22, c_1 + g_1, c_2 + g_2


@njit(cache=True)
def two_link_terms(p, t, q, dq, M, b):
    """Mass matrix and ``C dq + G`` (no friction) of the 2-DOF arm into arrays
    (see :func:`two_link_terms_scalar`).

    Args:
        p: parameters (``P_*`` layout). t: time [s] (payload switch).
        q [rad], dq [rad/s]: shape (2,). M: out, (2, 2) [kg m^2]. b: out, (2,) [N m].
    """
    M11, M12, M22, b1, b2 = two_link_terms_scalar(p, t, q[0], q[1], dq[0], dq[1])
    M[0, 0] = M11
    M[0, 1] = M12
    M[1, 0] = M12
    M[1, 1] = M22
    b[0] = b1
    b[1] = b2


@njit(cache=True)
def two_link_friction(p, dq, out):
    """Joint friction of eq. (36): ``Fv dq + Fc sgn(dq)`` [N m]."""
    out[0] = p[P_FV1] * dq[0] + p[P_FC1] * _sgn(dq[0])
    out[1] = p[P_FV2] * dq[1] + p[P_FC2] * _sgn(dq[1])


@njit(cache=True, inline="always")
def two_link_accel(p, t, q1, q2, dq1, dq2, tau1, tau2, d1, d2):
    """Forward dynamics of the 2-DOF arm on scalars, the fused loop's fast path.

    The same floating-point operations, in the same order, as :func:`plant_accel` for
    ``KIND_TWO_LINK`` (friction, then ``tau - tau_d - (C dq + G) - Fr``, then the 2 x 2 solve),
    so both give identical bits.

    Args:
        p: parameters (``P_*`` layout). t: time [s].
        q1, q2 [rad], dq1, dq2 [rad/s]: state. tau1, tau2 [N m]: torque. d1, d2 [N m]: ``tau_d``.

    Returns:
        ``(ok, ddq1, ddq2)`` [rad/s^2]; ``ok`` is False if ``M`` is not positive definite, and
        then the two values are the friction torques (what :func:`plant_accel` leaves in ``out``).
    """
    M11, M12, M22, b1, b2 = two_link_terms_scalar(p, t, q1, q2, dq1, dq2)
    return _two_link_solve(M11, M12, M22, b1, b2, p[P_FV1], p[P_FC1], p[P_FV2], p[P_FC2], dq1,
                           dq2, tau1, tau2, d1, d2)


@njit(cache=True, forceinline=True)
def _two_link_solve(M11, M12, M22, b1, b2, fv1, fc1, fv2, fc2, dq1, dq2, tau1, tau2, d1, d2):
    """``ddq = M^-1 (tau - tau_d - (C dq + G) - Fr)`` of the 2-DOF arm with the friction of
    eq. (36), ``Fr = Fv dq + Fc sgn(dq)``: ``(ok, ddq1, ddq2)`` [rad/s^2], or ``(False, Fr1,
    Fr2)`` when ``M`` is not positive definite."""
    f1 = fv1 * dq1 + fc1 * _sgn(dq1)
    f2 = fv2 * dq2 + fc2 * _sgn(dq2)
    r1 = tau1 - d1 - b1 - f1
    r2 = tau2 - d2 - b2 - f2
    det = M11 * M22 - M12 * M12
    if not det > 0.0:
        return False, f1, f2
    return True, (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det


@njit(cache=True)
def two_link_constants(p, payload_on):
    """The run's constants of :func:`two_link_terms_scalar`, computed once: the products of
    parameters that each stage would otherwise recompute (a C compiler folds them when the
    parameters are constants; here they are read at run time, so they are hoisted instead).

    Each is the leading factor of a product of that function, evaluated in its order, so
    :func:`two_link_accel_folded` gives the same bits as :func:`two_link_accel`.

    Args:
        p: parameters (``P_*`` layout).
        payload_on: with the payload added to ``m2`` (times ``t >= p[P_PAYLOAD_T]``).

    Returns:
        ``(l2^2 m2, 2 l1 l2 m2, l1^2 (m1 + m2), l1 l2 m2, l2 m2 g, (m1 + m2) l1 g, Fv1, Fc1,
        Fv2, Fc2)``.
    """
    l1 = p[P_L1]
    l2 = p[P_L2]
    m1 = p[P_M1]
    m2 = p[P_M2]
    if payload_on:
        m2 += p[P_PAYLOAD]
    g = p[P_G]
    return (l2 * l2 * m2, 2.0 * l1 * l2 * m2, l1 * l1 * (m1 + m2), l1 * l2 * m2, l2 * m2 * g,
            (m1 + m2) * l1 * g, p[P_FV1], p[P_FC1], p[P_FV2], p[P_FC2])


@njit(cache=True, forceinline=True)
def two_link_accel_folded(c, q1, q2, dq1, dq2, tau1, tau2, d1, d2):
    """:func:`two_link_accel` with the constants of :func:`two_link_constants` ``c`` (a tuple
    of scalars: no array is passed, so no reference count is touched per stage).

    ``M11 = l2^2 m2 + (2 l1 l2 m2) cos q2 + l1^2 (m1 + m2)``, ``M12 = l2^2 m2 + (l1 l2 m2)
    cos q2``, ``M22 = l2^2 m2``; the same operations in the same order as
    :func:`two_link_terms_scalar` and :func:`two_link_accel`, so the same bits.

    Returns:
        ``(ok, ddq1, ddq2)`` [rad/s^2], as :func:`two_link_accel`.
    """
    l2l2m2, twol1l2m2, l1l1m12, l1l2m2, l2m2g, m12l1g, fv1, fc1, fv2, fc2 = c
    c1, c2, s2, c12 = TR.arm_trig(q1, q2)
    M11 = l2l2m2 + twol1l2m2 * c2 + l1l1m12
    M12 = l2l2m2 + l1l2m2 * c2
    M22 = l2l2m2
    hh = l1l2m2 * s2
    # C(q, dq) dq, erratum 3: the second row carries dq1^2.
    c_1 = -hh * dq2 * dq2 - 2.0 * hh * dq1 * dq2
    c_2 = hh * dq1 * dq1
    g12 = l2m2g * c12
    g_1 = g12 + m12l1g * c1
    return _two_link_solve(M11, M12, M22, c_1 + g_1, c_2 + g12, fv1, fc1, fv2, fc2, dq1, dq2,
                           tau1, tau2, d1, d2)


def _data(context, builder, ty, value):
    """The data pointer of a C-contiguous array argument of an intrinsic."""
    if not (isinstance(ty, types.Array) and ty.layout == "C"):
        raise TypeError(f"a user plant's callback needs C-contiguous arrays, got {ty}")
    return context.make_array(ty)(context, builder, value).data


@intrinsic
def _call_user_terms(typingctx, address, q, dq, p, p_offset, M, b):
    """Call the ``terms`` callback at ``address`` (:data:`USER_TERMS_SIGNATURE`) with the
    user's parameters, ``p[p_offset:]``."""
    from llvmlite import ir

    sig = types.void(address, q, dq, p, p_offset, M, b)

    def codegen(context, builder, signature, args):
        addr, a_q, a_dq, a_p, off, a_m, a_b = args
        ty = signature.args
        i64, dblp = ir.IntType(64), ir.DoubleType().as_pointer()
        n = builder.extract_value(context.make_array(ty[1])(context, builder, a_q).shape, 0)
        n_p = builder.sub(builder.extract_value(
            context.make_array(ty[3])(context, builder, a_p).shape, 0), off)
        fnty = ir.FunctionType(ir.VoidType(), [dblp, dblp, dblp, i64, i64, dblp, dblp])
        builder.call(builder.inttoptr(addr, fnty.as_pointer()),
                     [_data(context, builder, ty[1], a_q), _data(context, builder, ty[2], a_dq),
                      builder.gep(_data(context, builder, ty[3], a_p), [off]), n, n_p,
                      _data(context, builder, ty[5], a_m), _data(context, builder, ty[6], a_b)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_user_friction(typingctx, address, dq, p, p_offset, out):
    """Call the ``friction`` callback at ``address`` (:data:`USER_FRICTION_SIGNATURE`)."""
    from llvmlite import ir

    sig = types.void(address, dq, p, p_offset, out)

    def codegen(context, builder, signature, args):
        addr, a_dq, a_p, off, a_out = args
        ty = signature.args
        i64, dblp = ir.IntType(64), ir.DoubleType().as_pointer()
        n = builder.extract_value(context.make_array(ty[1])(context, builder, a_dq).shape, 0)
        n_p = builder.sub(builder.extract_value(
            context.make_array(ty[2])(context, builder, a_p).shape, 0), off)
        fnty = ir.FunctionType(ir.VoidType(), [dblp, dblp, i64, i64, dblp])
        builder.call(builder.inttoptr(addr, fnty.as_pointer()),
                     [_data(context, builder, ty[1], a_dq),
                      builder.gep(_data(context, builder, ty[2], a_p), [off]), n, n_p,
                      _data(context, builder, ty[4], a_out)])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def plant_terms(kind, p, t, q, dq, M, b):
    """``M(q)`` and ``C(q, dq) dq + G(q)`` of the plant ``kind`` (no friction)."""
    if kind == KIND_TWO_LINK:
        two_link_terms(p, t, q, dq, M, b)
    elif kind == KIND_USER:
        _call_user_terms(np.int64(p[P_USER_TERMS]), q, dq, p, np.int64(P_USER0), M, b)


@njit(cache=True)
def plant_friction(kind, p, dq, out):
    """``Fr(dq)`` [N m] of the plant ``kind``."""
    if kind == KIND_TWO_LINK:
        two_link_friction(p, dq, out)
    elif kind == KIND_USER:
        _call_user_friction(np.int64(p[P_USER_FRICTION]), dq, p, np.int64(P_USER0), out)


@njit(cache=True)
def solve_spd(M, rhs, out):
    """Solve ``M x = rhs`` into ``out`` for a small symmetric positive definite ``M`` (Cholesky;
    ``M`` is overwritten by its factor). Returns False if ``M`` is not positive definite."""
    n = rhs.shape[0]
    if n == 2:
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        if not det > 0.0:
            return False
        out[0] = (M[1, 1] * rhs[0] - M[0, 1] * rhs[1]) / det
        out[1] = (M[0, 0] * rhs[1] - M[1, 0] * rhs[0]) / det
        return True
    return cholesky_solve(M, rhs, out)


@njit(cache=True)
def plant_accel(kind, p, t, q, dq, tau, tau_d, M, b, out):
    """Forward dynamics: ``ddq = M^-1 (tau - tau_d - C dq - G - Fr)`` [rad/s^2].

    ``M`` (n, n) and ``b`` (n,) are scratch; ``out`` receives the friction first, then the
    acceleration. Returns False if ``M`` is not positive definite (reported as divergence).
    """
    plant_terms(kind, p, t, q, dq, M, b)
    plant_friction(kind, p, dq, out)
    for i in range(q.shape[0]):
        b[i] = tau[i] - tau_d[i] - b[i] - out[i]
    return solve_spd(M, b, out)
