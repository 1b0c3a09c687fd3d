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

:func:`rk4_steps` is that sequence, written once. What a "vector" is, is the caller's: the
functions passed say how to form a stage's input (``point``) and the step's result
(``combine``), how to evaluate the acceleration and the disturbance, and whether to go on
after a substep. Three kinds of vector use it, all through the scalar arithmetic
:func:`rk4_point` and :func:`rk4_combine`, so every path gives the same bits:

* arrays of ``n`` joints (:func:`array_point`, :func:`rk4_sample`, in numpy
  :func:`rk4_sample_python`): every plant,
  :meth:`Plant.advance <tdcontrol.plants.base.Plant.advance>`,
  :class:`~tdcontrol.plants.numba_plant.NumbaPlant`, the fused loop's generic path and its plant
  effects (whose first-order states, the LuGre bristle and the actuator torque, ride along as
  extra velocities);
* pairs of scalars (:func:`pair_point`, :func:`pair_combine`): the fused loop's two-link path,
  where each array passed would cost a reference-count update;
* rows of the SIMD lanes' scratch (:mod:`tdcontrol.simulation._lanes`), eight runs at once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["rk4_point", "rk4_combine", "rk4_steps", "rk4_sample", "rk4_sample_python",
           "array_point", "array_combine", "pair_point", "pair_combine", "pair_carry_on",
           "PAIR_BUF", "state_finite"]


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
def rk4_steps(point, combine, accel, disturbance, carry_on, ctx, t, h, substeps, q, dq, a1_0,
              buf):
    """``substeps`` RK4 steps of ``h`` [s] from ``t`` [s], the torque held (the stages above).

    Args:
        point, combine, accel, disturbance, carry_on: compiled functions, resolved at compile
            time (this function is inlined into its callers; passed one by one, not in a
            tuple, which numba would type as first-class function values, called through a
            pointer and not inlined):
            ``point(ctx, x, c, slope, out)`` returns ``x + c slope`` (:func:`rk4_point` per
            entry; an array form writes ``out`` and returns it),
            ``combine(ctx, x, sixth, k1, k2, k3, k4)`` returns :func:`rk4_combine` per entry
            (an array form in place of ``x``),
            ``disturbance(ctx, t, sub, j)`` returns what ``accel`` needs of ``tau_d`` at stage
            ``j`` of substep ``sub`` (0 the start, 1 the midpoint, once for its two stages, 2
            the end),
            ``accel(ctx, t, q, dq, d, out)`` returns ``(ok, ddq)`` [rad/s^2] (``ok`` False
            if its solve failed),
            ``carry_on(ctx, ok, q, dq)`` says whether to go on after a substep.
        ctx: the callers' context, passed to every op.
        q, dq: the state [rad], [rad/s]; a1_0: the acceleration at ``t`` (the first stage;
            the caller has it, and it is not written).
        buf: ``(a1, a2, a3, a4, v2, v3, v4, qs)``, the ``out`` of the stage slopes and of a
            stage's position (placeholders for vectors that are values).

    Returns:
        ``(ok, q, dq)``: whether every stage of the last substep solved, and the new state.
    """
    b_a1, b_a2, b_a3, b_a4, b_v2, b_v3, b_v4, b_qs = buf
    half = 0.5 * h
    sixth = h / 6.0
    ok = True
    a1 = a1_0
    # The four stages run as a loop with one call of each op, not written out: numba inlines a
    # callee once per call site, and the acceleration (the arm's dynamics, its trigonometry)
    # is the largest inlined tree of the loops, so four call sites compiled it four times (18 s
    # of the 98 s a profiled first run spent compiling). Each stage does the same arithmetic
    # in the same order as the textbook form, so the results are the same bits.
    for sub in range(substeps):
        ts = t + sub * h
        a2 = a3 = a4 = a1  # placeholders of the slopes' type, each set before it is read
        v2 = v3 = v4 = dq
        ok1 = ok2 = ok3 = ok4 = True
        for j in range(0 if sub > 0 else 1, 4):
            # Stage j + 1 at ts + c: 1 at the start (given at sub 0), 2 and 3 at the midpoint
            # (one disturbance for both), 4 at the end.
            c = 0.0 if j == 0 else (h if j == 3 else half)
            if j != 2:
                d = disturbance(ctx, ts + c, sub, 0 if j == 0 else (1 if j == 1 else 2))
            if j == 0:
                qj = q
                vj = dq
            else:
                v_prev = dq if j == 1 else (v2 if j == 2 else v3)
                a_prev = a1 if j == 1 else (a2 if j == 2 else a3)
                vj = point(ctx, dq, c, a_prev, b_v2 if j == 1 else (b_v3 if j == 2 else b_v4))
                qj = point(ctx, q, c, v_prev, b_qs)
            okj, a = accel(ctx, ts + c, qj, vj, d,
                           b_a1 if j == 0 else (b_a2 if j == 1 else (b_a3 if j == 2 else b_a4)))
            if j == 0:
                ok1, a1 = okj, a
            elif j == 1:
                ok2, a2, v2 = okj, a, vj
            elif j == 2:
                ok3, a3, v3 = okj, a, vj
            else:
                ok4, a4, v4 = okj, a, vj
        q = combine(ctx, q, sixth, dq, v2, v3, v4)
        dq = combine(ctx, dq, sixth, a1, a2, a3, a4)
        ok = ok1 and ok2 and ok3 and ok4
        if not carry_on(ctx, ok, q, dq):
            break
    return ok, q, dq


@njit(cache=True, inline="always")
def array_point(ctx, x, c, slope, out):
    """:func:`rk4_steps`' ``point`` on arrays: ``out = x + c slope``."""
    for i in range(x.shape[0]):
        out[i] = rk4_point(x[i], c, slope[i])
    return out


@njit(cache=True, inline="always")
def array_combine(ctx, x, sixth, k1, k2, k3, k4):
    """:func:`rk4_steps`' ``combine`` on arrays, in place of ``x``."""
    for i in range(x.shape[0]):
        x[i] = rk4_combine(x[i], sixth, k1[i], k2[i], k3[i], k4[i])
    return x


@njit(cache=True, inline="always")
def array_carry_on(ctx, ok, q, dq):
    """Go on unless a solve failed while the state is still finite: a state that went
    non-finite runs on to the end of the sample (its callers report it as divergence)."""
    return ok or not state_finite(q, dq)


@njit(cache=True, inline="always")
def rk4_sample(accel, disturbance, ctx, t, h, substeps, q, dq, a1_0, scratch):
    """:func:`rk4_steps` on arrays, ``q`` [rad] and ``dq`` [rad/s] updated in place: the path
    of every plant of ``n`` joints. ``accel`` and ``disturbance`` as there; ``scratch``: eight
    arrays of shape (n,), its ``buf``. Returns False if a solve failed while the state was
    still finite."""
    return rk4_steps(array_point, array_combine, accel, disturbance, array_carry_on, ctx, t, h,
                     substeps, q, dq, a1_0, scratch)[0]


def _numpy_point(ctx, x, c, slope, out):
    """:func:`array_point` in numpy (the same operations, so the same bits)."""
    np.multiply(c, slope, out=out)
    return np.add(x, out, out=out)


def _numpy_combine(ctx, x, sixth, k1, k2, k3, k4):
    """:func:`array_combine` in numpy, in place of ``x`` (the same operations in order)."""
    x += sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _numpy_carry_on(ctx, ok, q, dq):
    """:func:`array_carry_on` in numpy."""
    return ok or not (np.isfinite(q).all() and np.isfinite(dq).all())


def rk4_sample_python(accel, disturbance, ctx, t, h, substeps, q, dq, a1_0, scratch):
    """:func:`rk4_sample` in plain Python, for plants written in Python (the ops in numpy)."""
    return rk4_steps.py_func(_numpy_point, _numpy_combine, accel, disturbance, _numpy_carry_on,
                             ctx, t, h, substeps, q, dq, a1_0, scratch)[0]


@njit(cache=True, inline="always")
def pair_point(ctx, x, c, slope, out):
    """:func:`rk4_steps`' ``point`` on a pair of scalars (two joints)."""
    return rk4_point(x[0], c, slope[0]), rk4_point(x[1], c, slope[1])


@njit(cache=True, inline="always")
def pair_combine(ctx, x, sixth, k1, k2, k3, k4):
    """:func:`rk4_steps`' ``combine`` on a pair of scalars."""
    return (rk4_combine(x[0], sixth, k1[0], k2[0], k3[0], k4[0]),
            rk4_combine(x[1], sixth, k1[1], k2[1], k3[1], k4[1]))


@njit(cache=True, inline="always")
def pair_carry_on(ctx, ok, q, dq):
    """The scalar path stops at the first failed solve."""
    return ok


#: ``buf`` of :func:`rk4_steps` for pairs, which are values.
PAIR_BUF = (0, 0, 0, 0, 0, 0, 0, 0)
