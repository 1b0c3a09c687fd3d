"""The one integrator of every plant: the classical fourth-order Runge-Kutta method (RK4).

For the second-order system ``dq/dt = dq``, ``d(dq)/dt = ddq(t, q, dq)`` of eq. (1) one step of
``h`` [s] from ``t`` evaluates the acceleration four times,

.. math::
    a_1 &= \\ddot q(t, q, v), &\\quad v_1 &= v \\\\
    a_2 &= \\ddot q(t + h/2,\\ q + \\tfrac h2 v_1,\\ v + \\tfrac h2 a_1), &\\quad
        v_2 &= v + \\tfrac h2 a_1 \\\\
    a_3 &= \\ddot q(t + h/2,\\ q + \\tfrac h2 v_2,\\ v + \\tfrac h2 a_2), &\\quad
        v_3 &= v + \\tfrac h2 a_2 \\\\
    a_4 &= \\ddot q(t + h,\\ q + h v_3,\\ v + h a_3), &\\quad v_4 &= v + h a_3

and combines them as ``q + h/6 (v_1 + 2 v_2 + 2 v_3 + v_4)``,
``v + h/6 (a_1 + 2 a_2 + 2 a_3 + a_4)``.

:func:`rk4_point` (a stage's input) and :func:`rk4_combine` (the step's result) are that
arithmetic, written once. The stages are sequenced once for arrays, :func:`rk4_sample` (every
plant of ``n`` joints: :meth:`Plant.advance <tdcontrol.plants.base.Plant.advance>`,
:class:`~tdcontrol.plants.numba_plant.NumbaPlant`, the fused loop's generic path and its plant
effects, whose first-order states, the LuGre bristle and the actuator torque, ride along as
extra velocities), and once
more on scalars, :func:`rk4_sample2` (the fused loop's two-link path, where each array passed
would cost a reference-count update); the SIMD lanes (:mod:`tdcontrol.simulation._lanes`)
interleave eight runs stage by stage from the same two helpers. All take the stages in the
same order, so the paths agree bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["rk4_point", "rk4_combine", "rk4_sample", "rk4_sample2", "state_finite"]


@njit(cache=True, inline="always")
def rk4_point(x, c, slope):
    """A stage's input ``x + c slope`` (``c`` is ``h/2`` or ``h`` [s])."""
    return x + c * slope


@njit(cache=True, inline="always")
def rk4_combine(x, sixth, k1, k2, k3, k4):
    """The step's result ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``, given ``sixth = h / 6``."""
    return x + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(cache=True, inline="always")
def state_finite(q, dq):
    """True if every entry of ``q`` and ``dq`` is finite."""
    for i in range(q.shape[0]):
        if not (np.isfinite(q[i]) and np.isfinite(dq[i])):
            return False
    return True


@njit(cache=True, inline="always")
def rk4_sample(accel, disturbance, ctx, t, h, substeps, q, dq, a1_0, scratch):
    """``substeps`` RK4 steps of ``h`` [s] from ``t`` [s] on arrays, the torque held, ``q``
    [rad] and ``dq`` [rad/s] updated in place: the path of every plant of ``n`` joints.

    ``accel(ctx, t, q, dq, out) -> ok`` writes the acceleration [rad/s^2] under the
    disturbance last set by ``disturbance(ctx, t, sub, j)`` at stage ``j`` of substep ``sub``
    (0 the start, 1 the midpoint, set once for its two stages, 2 the end); ``ok`` is False if
    its solve failed. ``a1_0`` is the acceleration at ``t`` (the first stage; the caller
    has it, and it is left as is). ``scratch``: eight arrays of shape (n,), ``(a1, a2, a3,
    a4, v2, v3, v4, qs)``: the stage slopes and a stage's position.

    Inlined in compiled callers (``accel`` and ``disturbance`` resolve at compile time);
    plain Python through ``rk4_sample.py_func``.

    Returns:
        False at once when a solve failed while the state is still finite; a state that went
        non-finite runs on to the end of the sample (its callers report it as divergence).
    """
    a1, a2, a3, a4, v2, v3, v4, qs = scratch
    n = q.shape[0]
    half = 0.5 * h
    sixth = h / 6.0
    ok = True
    for sub in range(substeps):
        ts = t + sub * h
        if sub == 0:
            for i in range(n):
                a1[i] = a1_0[i]
        else:
            disturbance(ctx, ts, sub, 0)
            ok = accel(ctx, ts, q, dq, a1)
        disturbance(ctx, ts + half, sub, 1)
        for i in range(n):
            qs[i] = rk4_point(q[i], half, dq[i])
            v2[i] = rk4_point(dq[i], half, a1[i])
        ok &= accel(ctx, ts + half, qs, v2, a2)
        for i in range(n):
            qs[i] = rk4_point(q[i], half, v2[i])
            v3[i] = rk4_point(dq[i], half, a2[i])
        ok &= accel(ctx, ts + half, qs, v3, a3)
        disturbance(ctx, ts + h, sub, 2)
        for i in range(n):
            qs[i] = rk4_point(q[i], h, v3[i])
            v4[i] = rk4_point(dq[i], h, a3[i])
        ok &= accel(ctx, ts + h, qs, v4, a4)
        for i in range(n):
            q[i] = rk4_combine(q[i], sixth, dq[i], v2[i], v3[i], v4[i])
            dq[i] = rk4_combine(dq[i], sixth, a1[i], a2[i], a3[i], a4[i])
        if not ok and state_finite(q, dq):
            return False
    return ok


@njit(cache=True, inline="always")
def rk4_sample2(accel, actx, disturbance, dctx, t, h, substeps, x1, x2, v1, v2, u1, u2, a1_0,
                a2_0):
    """``substeps`` RK4 steps of ``h`` [s] from ``t`` [s] of a two-joint plant on scalars (the
    torque ``u1``, ``u2`` [N m] held), the state in local variables: the fused loop's path for
    the two-link arm, where each array argument would cost a reference-count update.

    ``accel(actx, t, x1, x2, v1, v2, u1, u2, d1, d2) -> (ok, a1, a2)`` is the acceleration
    under the disturbance ``disturbance(dctx, t, sub, j) -> (d1, d2)`` [N m] at stage ``j``
    (0 the start, 1 the midpoint, evaluated once for its two stages, 2 the end) of substep
    ``sub``; ``a1_0``, ``a2_0`` is the acceleration at ``t`` (the first stage). The arithmetic
    of :func:`rk4_sample`, in its order.

    Returns:
        ``(ok, x1, x2, v1, v2)``; ``ok`` is False once a stage's solve failed (the substeps
        stop there).
    """
    half = 0.5 * h
    sixth = h / 6.0
    ok = True
    for sub in range(substeps):
        ts = t + sub * h
        if sub == 0:
            a1 = a1_0
            a2 = a2_0
        else:
            d1, d2 = disturbance(dctx, ts, sub, 0)
            ok, a1, a2 = accel(actx, ts, x1, x2, v1, v2, u1, u2, d1, d2)
        # Stage 2 at the midpoint, from k1 = (v, a).
        d1, d2 = disturbance(dctx, ts + half, sub, 1)
        w1 = rk4_point(v1, half, a1)
        w2 = rk4_point(v2, half, a2)
        ok2, b1, b2 = accel(actx, ts + half, rk4_point(x1, half, v1), rk4_point(x2, half, v2),
                            w1, w2, u1, u2, d1, d2)
        # Stage 3 at the midpoint, from k2 = (w, b).
        y1 = rk4_point(v1, half, b1)
        y2 = rk4_point(v2, half, b2)
        ok3, c1, c2 = accel(actx, ts + half, rk4_point(x1, half, w1), rk4_point(x2, half, w2),
                            y1, y2, u1, u2, d1, d2)
        # Stage 4 at the end, from k3 = (y, c).
        d1, d2 = disturbance(dctx, ts + h, sub, 2)
        z1 = rk4_point(v1, h, c1)
        z2 = rk4_point(v2, h, c2)
        ok4, e1, e2 = accel(actx, ts + h, rk4_point(x1, h, y1), rk4_point(x2, h, y2), z1, z2,
                            u1, u2, d1, d2)
        x1 = rk4_combine(x1, sixth, v1, w1, y1, z1)
        x2 = rk4_combine(x2, sixth, v2, w2, y2, z2)
        v1 = rk4_combine(v1, sixth, a1, b1, c1, e1)
        v2 = rk4_combine(v2, sixth, a2, b2, c2, e2)
        ok = ok and ok2 and ok3 and ok4
        if not ok:
            break
    return ok, x1, x2, v1, v2
