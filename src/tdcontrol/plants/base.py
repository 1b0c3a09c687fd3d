"""The plant interface: what the simulator needs from a robot model.

Three kinds of plant exist:

* **analytic** plants (``TwoLinkArm``) give a compiled forward-dynamics kernel through
  :meth:`Plant.kernel`; ``simulate`` then runs one fused compiled loop;
* **engine** plants (``MujocoPlant``) step themselves: ``simulate`` calls :meth:`Plant.reset`
  once and :meth:`Plant.advance` once per control sample;
* **Python** plants: a subclass that implements only ``mass_matrix(q)`` and ``bias(q, dq)``
  (optionally ``friction(dq)`` and ``torque_limit``) runs through the same stepping loop, on
  the generic :meth:`Plant.reset` / :meth:`Plant.advance` below: fixed-step RK4 of eq. (1) with
  the disturbance at every stage, the fused loop's scheme operation for operation (so the
  two-link arm written in Python matches the compiled loop to round-off). It is correct first
  and slow: every RK4 stage is a Python call (about 40 per sample at ``substeps=10``).

Every plant can also report ``mass_matrix(q)`` and ``bias(q, dq)`` for analysis and for the
model-based baseline; controllers never see a plant (model-free), only ``ComputedTorque`` is
handed one explicitly.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .. import _validate as v
from ..errors import ParameterError, ParameterTypeError, ShapeError
from .rk4 import rk4_sample_python

__all__ = ["Plant"]


def stage_disturbances(t: float, h: float, substeps: int, n: int, disturbance) -> np.ndarray:
    """``tau_d`` [N m] at the RK4 stages of :meth:`Plant.advance` from ``t`` [s] in steps of
    ``h`` [s]: shape (substeps, 3, n), the start, midpoint and end of each substep, at the
    times :func:`~tdcontrol.plants.rk4.rk4_sample` takes them (``ts = t + sub h``, ``ts + h/2``,
    ``ts + h``; the same bits); zeros without a disturbance. For the compiled ``advance`` of
    the plants that read the disturbance from a table."""
    if disturbance is None:
        return np.zeros((substeps, 3, n))
    return np.array([[disturbance(ts), disturbance(ts + 0.5 * h), disturbance(ts + h)]
                     for ts in (t + sub * h for sub in range(substeps))], dtype=float)


class Plant(ABC):
    """A robot arm with ``n`` actuated joints, torque controlled.

    Conventions: joint positions ``q`` [rad], velocities ``dq`` [rad/s], torques ``tau`` [N m],
    all shape (n,). The disturbance ``tau_d`` enters as in eq. (1) of the paper:
    ``M ddq + C dq + G + Fr + tau_d = tau``.
    """

    #: Number of actuated joints.
    n: int

    @abstractmethod
    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia ``M(q)`` [kg m^2], shape (n, n)."""

    @abstractmethod
    def bias(self, q, dq) -> np.ndarray:
        """``C(q, dq) dq + G(q)`` [N m], shape (n,), without friction."""

    def friction(self, dq) -> np.ndarray:
        """Joint friction torque ``Fr(dq)`` [N m], shape (n,). Default: none."""
        return np.zeros(self.n)

    def kernel(self):
        """``(kind, params)`` of a compiled forward-dynamics kernel, or None for engine plants."""
        return None

    @property
    def torque_limit(self) -> np.ndarray | None:
        """Per-joint actuator limit [N m], shape (n,), or None if unlimited."""
        return None

    #: Whether :meth:`advance` also takes ``disturbance`` as the array of ``tau_d`` at its
    #: engine steps, shape (substeps, n), so the loop need not call back into Python per step.
    advance_takes_rows = False

    # The generic stepping of a Python plant; engine plants override both.
    def reset(self, q0, dq0=None) -> None:
        """Put the plant at ``q0`` [rad] with velocity ``dq0`` [rad/s] (default 0).

        Also checks once that :meth:`mass_matrix` and :meth:`bias` return what the simulator
        needs, so that a plant written by hand fails here with a message that says what to fix.
        """
        own = type(self).__name__
        n = getattr(self, "n", None)
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ParameterTypeError(
                f"{own}.n must be the number of joints (an int >= 1), got {v.fmt(n)}: set it as "
                "a class or instance attribute", owner=own, name="n", value=n)
        q0 = v.check_array(own, "q0", q0, (n,))
        dq0 = np.zeros(n) if dq0 is None else v.check_array(own, "dq0", dq0, (n,))
        for what, value, shape in (("mass_matrix(q)", lambda: self.mass_matrix(q0), (n, n)),
                                   ("bias(q, dq)", lambda: self.bias(q0, dq0), (n,)),
                                   ("friction(dq)", lambda: self.friction(dq0), (n,))):
            out = np.asarray(value(), dtype=float)
            if out.shape != shape:
                raise ShapeError(f"{own}.{what} must return an array of shape {shape}, got "
                                 f"shape {out.shape}", owner=own, name=what.split("(")[0],
                                 value=out)
        self._state_q = q0.copy()
        self._state_dq = dq0.copy()

    def advance(self, t: float, tau, dt: float, substeps: int = 1, disturbance=None) -> tuple:
        """Hold ``tau`` [N m] for ``dt`` [s] from time ``t`` [s]: ``substeps`` fixed RK4 steps of
        eq. (1); return the new ``(q, dq)`` [rad], [rad/s].

        ``disturbance(t) -> (n,)`` [N m] gives ``tau_d`` at the RK4 stages (start, midpoint,
        end: :func:`~tdcontrol.plants.rk4.rk4_sample`), or None: the arithmetic of the fused
        loop's generic path, in the same order. A singular mass matrix makes the state NaN
        (reported as divergence).
        """
        if not hasattr(self, "_state_q"):
            raise ParameterError(f"{type(self).__name__}.advance: call reset(q0, dq0) first",
                                 owner=type(self).__name__, name="advance")
        n = self.n
        tau = np.asarray(tau, dtype=float)
        tau_d = np.zeros(n)  # the disturbance of the current stage

        def set_disturbance(ctx, ts, sub, stage):
            if disturbance is not None:
                tau_d[:] = disturbance(ts)
            return tau_d

        def accel(ctx, ts, q, dq, d, out):
            try:
                out[:] = self.accel(ts, q, dq, tau, d)
            except np.linalg.LinAlgError:
                out[:] = np.nan
            return True, out  # a NaN acceleration shows as a NaN state, reported as divergence

        h = dt / substeps
        q, dq = self._state_q.copy(), self._state_dq.copy()
        a1 = np.empty(n)
        accel(None, t, q, dq, set_disturbance(None, t, 0, 0), a1)
        rk4_sample_python(accel, set_disturbance, None, t, h, substeps, q, dq, a1,
                          tuple(np.empty(n) for _ in range(8)))
        self._state_q, self._state_dq = q, dq
        return q.copy(), dq.copy()

    def accel(self, t, q, dq, tau, tau_d=None) -> np.ndarray:
        """Forward dynamics ``ddq`` [rad/s^2] from eq. (1), evaluated in Python (for analysis)."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        tau_d = np.zeros(self.n) if tau_d is None else np.asarray(tau_d, dtype=float)
        rhs = np.asarray(tau, dtype=float) - tau_d - self.bias(q, dq) - self.friction(dq)
        return np.linalg.solve(self.mass_matrix(q), rhs)
