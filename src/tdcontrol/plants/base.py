"""The plant interface: what the simulator needs from a robot model.

Two kinds of plant exist:

* **analytic** plants (``TwoLinkArm``) give a compiled forward-dynamics kernel through
  :meth:`Plant.kernel`; ``simulate`` then runs one fused compiled loop;
* **engine** plants (``MujocoPlant``) step themselves: ``simulate`` calls :meth:`Plant.reset`
  once and :meth:`Plant.advance` once per control sample.

Every plant can also report ``mass_matrix(q)`` and ``bias(q, dq)`` for analysis and for the
model-based baseline; controllers never see a plant (model-free), only ``ComputedTorque`` is
handed one explicitly.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

__all__ = ["Plant"]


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

    # Engine plants implement these two; analytic plants run inside the fused loop instead.
    def reset(self, q0, dq0) -> None:
        """Put the plant at ``q0`` [rad], ``dq0`` [rad/s] (engine plants)."""
        raise NotImplementedError(f"{type(self).__name__} runs in the compiled loop")

    def advance(self, t: float, tau, dt: float, substeps: int, disturbance) -> tuple:
        """Hold ``tau`` for ``dt`` [s] in ``substeps`` engine steps from time ``t``; return the
        new ``(q, dq)``. ``disturbance(t) -> (n,)`` gives ``tau_d`` (engine plants)."""
        raise NotImplementedError(f"{type(self).__name__} runs in the compiled loop")

    def accel(self, t, q, dq, tau, tau_d=None) -> np.ndarray:
        """Forward dynamics ``ddq`` [rad/s^2] from eq. (1), evaluated in Python (for analysis)."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        tau_d = np.zeros(self.n) if tau_d is None else np.asarray(tau_d, dtype=float)
        rhs = np.asarray(tau, dtype=float) - tau_d - self.bias(q, dq) - self.friction(dq)
        return np.linalg.solve(self.mass_matrix(q), rhs)
