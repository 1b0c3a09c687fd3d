"""Forward kinematics of an end effector: what a task-space controller needs from the arm.

A :class:`Kinematics` maps joint positions ``q`` [rad] (shape (n,)) to the end effector's
position ``x(q)`` [m] (shape (3,), world frame) and gives the Jacobian ``J(q) = dx/dq`` and the
drift ``dJ/dt dq``, so that

.. math::
    \\dot x = J(q)\\,\\dot q,\\qquad
    \\ddot x = J(q)\\,\\ddot q + \\dot J(q, \\dot q)\\,\\dot q.

It carries no dynamics (no masses, no inertia): a task-space TDC controller is handed one and
stays model-free in the dynamics. Implementations: :class:`TwoLinkKinematics` (the paper's
planar arm, analytic) and, for MuJoCo plants, ``MujocoPlant.kinematics(site=...)``. A user
writes one by subclassing :class:`Kinematics` and implementing :meth:`~Kinematics.position`
and :meth:`~Kinematics.jacobian` (``jacobian_dot_qdot`` has a finite-difference default).

Orientation is optional: a kinematics that implements :meth:`~Kinematics.rotation` and
:meth:`~Kinematics.angular_jacobian` lets a controller also track a rotation, with the
orientation error written as a rotation vector (:func:`rotation_error`).

:attr:`Kinematics.task_axes` names the position components a controller tracks (the planar arm
moves in x-y only, so its z row is identically zero and is left out).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from . import _validate as v

__all__ = ["Kinematics", "TwoLinkKinematics", "damped_pinv", "rotation_error", "rotation_vector"]

#: Step of the central difference of the default :meth:`Kinematics.jacobian_dot_qdot` [s].
JDOT_STEP = 1e-6


class Kinematics(ABC):
    """The end effector of an ``n``-joint arm.

    Attributes:
        n: number of joints.
        task_axes: indices (into x, y, z) of the position components a task-space controller
            tracks; default all three.
        has_orientation: whether :meth:`rotation` and :meth:`angular_jacobian` are available.
    """

    n: int
    task_axes: tuple = (0, 1, 2)
    has_orientation: bool = False

    @abstractmethod
    def position(self, q) -> np.ndarray:
        """End-effector position ``x(q)`` [m], world frame, shape (3,)."""

    @abstractmethod
    def jacobian(self, q) -> np.ndarray:
        """Translational Jacobian ``J(q) = dx/dq`` [m/rad], shape (3, n)."""

    def jacobian_dot_qdot(self, q, dq) -> np.ndarray:
        """``dJ/dt dq`` [m/s^2], shape (3,): the task acceleration at zero joint acceleration.

        Default: a central difference of ``J`` along the motion,
        ``(J(q + h dq) - J(q - h dq)) / (2 h) dq`` with ``h = JDOT_STEP`` [s] (error of order
        ``h^2``); implementations override it with the exact expression where they have one.
        """
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        h = JDOT_STEP
        return (self.jacobian(q + h * dq) - self.jacobian(q - h * dq)) @ dq / (2.0 * h)

    # -- optional orientation ----------------------------------------------------------------
    def rotation(self, q) -> np.ndarray:
        """End-effector orientation ``R(q)`` (world from end effector), shape (3, 3)."""
        raise NotImplementedError(f"{type(self).__name__} has no orientation")

    def angular_jacobian(self, q) -> np.ndarray:
        """Rotational Jacobian [1], ``omega = J_r(q) dq`` (world frame), shape (3, n)."""
        raise NotImplementedError(f"{type(self).__name__} has no orientation")

    def angular_jacobian_dot_qdot(self, q, dq) -> np.ndarray:
        """``dJ_r/dt dq`` [rad/s^2], shape (3,); default a central difference as for
        :meth:`jacobian_dot_qdot`."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        h = JDOT_STEP
        return ((self.angular_jacobian(q + h * dq) - self.angular_jacobian(q - h * dq)) @ dq
                / (2.0 * h))

    def positions(self, q) -> np.ndarray:
        """:meth:`position` of every row of ``q`` (shape (N, n)) [m], shape (N, 3)."""
        q = np.asarray(q, dtype=float)
        return np.array([self.position(row) for row in q]).reshape(len(q), 3)


def damped_pinv(J, damping: float) -> np.ndarray:
    """Damped least-squares inverse ``J^T (J J^T + lambda^2 I)^-1`` of ``J`` (shape (m, n)).

    Wampler's and Nakamura's singularity-robust inverse: it minimises
    ``|J dq - v|^2 + lambda^2 |dq|^2``, so every singular value ``sigma`` of ``J`` becomes
    ``sigma / (sigma^2 + lambda^2)`` and the inverse is bounded by ``1 / (2 lambda)`` however
    close ``J`` comes to a singularity; away from one (``sigma >> lambda``) it is the
    pseudo-inverse up to a relative error ``(lambda / sigma)^2``.

    Args:
        J: a Jacobian, shape (m, n).
        damping: ``lambda`` >= 0, in the units of ``J`` ([m] for a translational Jacobian);
            0 gives the Moore-Penrose pseudo-inverse (unbounded at a singularity).

    Returns:
        Shape (n, m).
    """
    J = np.asarray(J, dtype=float)
    if damping == 0.0:
        return np.linalg.pinv(J)
    A = J @ J.T + (damping * damping) * np.eye(J.shape[0])
    return np.linalg.solve(A, J).T


def rotation_vector(R) -> np.ndarray:
    """The rotation vector ``theta u`` [rad] of a rotation matrix (the matrix logarithm),
    shape (3,); ``|theta| <= pi``."""
    R = np.asarray(R, dtype=float)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # 2 sin(theta) u
    sin = 0.5 * float(np.linalg.norm(w))
    # atan2 keeps theta accurate at both ends, where arccos of the trace is not.
    theta = float(np.arctan2(sin, 0.5 * (np.trace(R) - 1.0)))
    if theta < 1e-8:
        return 0.5 * w  # first order: R = I + [w]x
    if np.pi - theta < 1e-6:
        # Near a half turn sin(theta) vanishes: take the axis from R + I = 2 u u^T + O(pi - theta).
        B = 0.5 * (R + np.eye(3))
        axis = B[int(np.argmax(np.diag(B)))]
        axis = axis / np.linalg.norm(axis)
        return theta * (axis if axis @ w >= 0.0 else -axis)
    return (theta / (2.0 * sin)) * w


def rotation_error(R_d, R) -> np.ndarray:
    """Orientation error ``e_R = log(R_d R^T)`` as a rotation vector [rad], world frame, shape
    (3,): the rotation that takes ``R`` onto ``R_d``. For small errors
    ``d e_R / dt = omega_d - omega``."""
    return rotation_vector(np.asarray(R_d, dtype=float) @ np.asarray(R, dtype=float).T)


class TwoLinkKinematics(Kinematics):
    """The tip of the paper's planar two-link arm: angles from the horizontal, ``q2`` relative
    to link 1, gravity along -y in the plane of motion (as in
    :class:`~tdcontrol.plants.TwoLinkArm`).

    .. math::
        x = l_1 \\cos q_1 + l_2 \\cos(q_1 + q_2),\\qquad
        y = l_1 \\sin q_1 + l_2 \\sin(q_1 + q_2),\\qquad z = 0

    The arm is singular where ``sin q2 = 0`` (stretched out or folded back).

    Args:
        l1, l2: link lengths [m]; default the paper's 1 m and 0.8 m.
    """

    n = 2
    task_axes = (0, 1)

    def __init__(self, l1: float = 1.0, l2: float = 0.8):
        own = "TwoLinkKinematics"
        self.l1 = v.check_number(own, "l1", l1, lo=0.0, lo_open=True)
        self.l2 = v.check_number(own, "l2", l2, lo=0.0, lo_open=True)

    def __repr__(self):
        return f"TwoLinkKinematics(l1={self.l1:g}, l2={self.l2:g})"

    def _q(self, q):
        return v.check_array("TwoLinkKinematics", "q", q, (2,))

    def position(self, q) -> np.ndarray:
        q1, q2 = self._q(q)
        return np.array([self.l1 * np.cos(q1) + self.l2 * np.cos(q1 + q2),
                         self.l1 * np.sin(q1) + self.l2 * np.sin(q1 + q2), 0.0])

    def positions(self, q) -> np.ndarray:
        q = v.check_array("TwoLinkKinematics", "q", q, (None, 2))
        q12 = q[:, 0] + q[:, 1]
        return np.stack([self.l1 * np.cos(q[:, 0]) + self.l2 * np.cos(q12),
                         self.l1 * np.sin(q[:, 0]) + self.l2 * np.sin(q12),
                         np.zeros(len(q))], axis=1)

    def jacobian(self, q) -> np.ndarray:
        q1, q2 = self._q(q)
        s1, c1 = np.sin(q1), np.cos(q1)
        s12, c12 = np.sin(q1 + q2), np.cos(q1 + q2)
        return np.array([[-self.l1 * s1 - self.l2 * s12, -self.l2 * s12],
                         [self.l1 * c1 + self.l2 * c12, self.l2 * c12],
                         [0.0, 0.0]])

    def jacobian_dot_qdot(self, q, dq) -> np.ndarray:
        """Exact: ``-(l1 dq1^2 (cos q1, sin q1) + l2 (dq1 + dq2)^2 (cos q12, sin q12))``."""
        q1, q2 = self._q(q)
        dq1, dq2 = v.check_array("TwoLinkKinematics", "dq", dq, (2,))
        w1, w12 = dq1 * dq1, (dq1 + dq2) ** 2
        return np.array([-self.l1 * np.cos(q1) * w1 - self.l2 * np.cos(q1 + q2) * w12,
                         -self.l1 * np.sin(q1) * w1 - self.l2 * np.sin(q1 + q2) * w12, 0.0])

    def inverse(self, x, elbow: int = 1) -> np.ndarray:
        """Joint positions [rad] that put the tip at ``x = (x, y)`` [m] (closed form).

        Args:
            x: tip position [m], shape (2,) or (3,) (z ignored).
            elbow: ``+1`` for ``q2 >= 0``, ``-1`` for ``q2 <= 0``.

        Raises:
            ParameterError: ``x`` is not finite or out of reach, or ``elbow`` is not 1 or -1.
            ShapeError: ``x`` has neither shape (2,) nor (3,).
        """
        own = "TwoLinkKinematics.inverse"
        x = v.check_array(own, "x", x, (None,))
        if x.shape not in ((2,), (3,)):
            v.reject(own, "x", "have shape (2,) or (3,)", x, v.ShapeError)
        if isinstance(elbow, bool) or elbow not in (1, -1):
            v.reject(own, "elbow", "be 1 or -1", elbow)
        px, py = float(x[0]), float(x[1])
        with np.errstate(over="ignore", invalid="ignore"):  # a huge x: c2 = inf, refused below
            c2 = (px * px + py * py - self.l1**2 - self.l2**2) / (2.0 * self.l1 * self.l2)
        if not abs(c2) <= 1.0 + 1e-12:
            v.reject(own, "x", f"be within reach, |x| in [{abs(self.l1 - self.l2):g}, "
                     f"{self.l1 + self.l2:g}] m", x)
        q2 = elbow * np.arccos(np.clip(c2, -1.0, 1.0))
        q1 = np.arctan2(py, px) - np.arctan2(self.l2 * np.sin(q2), self.l1 + self.l2 * np.cos(q2))
        return np.array([q1, q2])
