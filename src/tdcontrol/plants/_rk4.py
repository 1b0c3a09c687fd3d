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
arithmetic, written once; they take scalars or arrays alike, compiled or in plain Python, and
every integrator of the package is built from them in this order, so the paths agree bit for
bit: :func:`rk4_substep` (arrays: :meth:`Plant.advance <tdcontrol.plants.base.Plant.advance>`
and :class:`~tdcontrol.plants.numba_plant.NumbaPlant`), the fused loop's generic and scalar
two-link paths (:mod:`tdcontrol.simulation._loop`) and the SIMD lanes
(:mod:`tdcontrol.simulation._lanes`).
"""

from __future__ import annotations

from numba import njit

__all__ = ["rk4_point", "rk4_combine", "rk4_substep"]


@njit(cache=True, inline="always")
def rk4_point(x, c, slope):
    """A stage's input ``x + c slope`` (``c`` is ``h/2`` or ``h`` [s])."""
    return x + c * slope


@njit(cache=True, inline="always")
def rk4_combine(x, sixth, k1, k2, k3, k4):
    """The step's result ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``, given ``sixth = h / 6``."""
    return x + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(cache=True, inline="always")
def rk4_substep(accel, args, t, h, q, dq):
    """One RK4 step of ``h`` [s] from ``t`` [s] on arrays ``q`` [rad], ``dq`` [rad/s]; returns
    the new ``(q, dq)`` (new arrays).

    ``accel(t, q, dq, stage, args) -> ddq`` [rad/s^2] is the plant's acceleration at the stage
    ``stage`` (0 the start, 1 the midpoint, twice, 2 the end) with the caller's ``args``.
    Inlined in compiled callers (``accel`` then resolves at compile time); plain Python through
    ``rk4_substep.py_func``.
    """
    half = 0.5 * h
    a1 = accel(t, q, dq, 0, args)
    v2 = rk4_point(dq, half, a1)
    a2 = accel(t + half, rk4_point(q, half, dq), v2, 1, args)
    v3 = rk4_point(dq, half, a2)
    a3 = accel(t + half, rk4_point(q, half, v2), v3, 1, args)
    v4 = rk4_point(dq, h, a3)
    a4 = accel(t + h, rk4_point(q, h, v3), v4, 2, args)
    sixth = h / 6.0
    return rk4_combine(q, sixth, dq, v2, v3, v4), rk4_combine(dq, sixth, a1, a2, a3, a4)
