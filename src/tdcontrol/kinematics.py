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

**Compiled kinematics.** A kinematics may also offer a compiled form of itself,
:meth:`Kinematics.compiled_handles`: the address of a C-callable function of
:data:`KINEMATICS_SIGNATURE` (a numba ``cfunc``) and the integers and floats it reads. A
task-space controller then runs its whole sample in one compiled call
(``controllers/_task_kernels.py``); without one (the default, and every user's
:class:`Kinematics` subclass) it calls the Python methods. The function fills, for ``n``
joints, one array laid out by :func:`out_layout`: the position ``x`` [m] (3), the rotation
``R`` row-major (9), ``J`` [m/rad] row-major (3 n), ``J_r`` (3 n), ``dJ dq`` [m/s^2] (3),
``dJ_r dq`` [rad/s^2] (3), then ``6 n`` of scratch for its own use; the rotation, ``J_r``
and ``dJ_r dq`` only when asked (``flags & KIN_ORIENTATION``). :class:`TwoLinkKinematics`
offers its closed form; ``MujocoKinematics`` calls the engine's own C functions.

:attr:`Kinematics.task_axes` names the position components a controller tracks (the planar arm
moves in x-y only, so its z row is identically zero and is left out).
"""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numba import cfunc, config, njit, types

from . import _validate as v

__all__ = ["Kinematics", "TwoLinkKinematics", "KinematicsHandles", "KINEMATICS_SIGNATURE",
           "KIN_ORIENTATION", "out_layout", "damped_pinv", "rotation_error", "rotation_vector"]

#: Step of the central difference of the default :meth:`Kinematics.jacobian_dot_qdot` [s].
JDOT_STEP = 1e-6

#: The C signature of a compiled kinematics (:meth:`Kinematics.compiled_handles`):
#: ``void f(const int64 *ints, const double *floats, const double *q, const double *dq,
#: int64 n, int64 flags, double *out)``; ``q`` [rad] and ``dq`` [rad/s] have ``n`` entries,
#: ``out`` the :func:`out_layout` of ``n``.
KINEMATICS_SIGNATURE = types.void(types.CPointer(types.int64), types.CPointer(types.float64),
                                  types.CPointer(types.float64), types.CPointer(types.float64),
                                  types.int64, types.int64, types.CPointer(types.float64))
#: ``flags`` bit: also the rotation, ``J_r`` and ``dJ_r dq``.
KIN_ORIENTATION = 1
#: Offsets in ``out`` of the position and of the rotation matrix.
OUT_X, OUT_R = 0, 3


@njit(cache=True, inline="always")
def out_layout(n):
    """Offsets in the output of a compiled kinematics of ``n`` joints: ``(J, J_r, dJ dq,
    dJ_r dq, scratch, size)``; the position is at :data:`OUT_X`, the rotation at
    :data:`OUT_R`."""
    jp = 12
    jr = jp + 3 * n
    dp = jr + 3 * n
    dr = dp + 3
    scratch = dr + 3
    return jp, jr, dp, dr, scratch, scratch + 6 * n


@dataclass(frozen=True)
class KinematicsHandles:
    """A compiled kinematics (see the module docstring).

    Attributes:
        address: of a C function of :data:`KINEMATICS_SIGNATURE`, valid in this process only.
        ints, floats: what it reads (int64 and float64 arrays, copied by the caller, so the
            addresses they hold must stay valid as long as the kinematics lives).
        keep: an object to keep alive with the handles (the compiled function).
    """

    address: int
    ints: np.ndarray
    floats: np.ndarray
    keep: object = None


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

    def compiled_handles(self) -> KinematicsHandles | None:
        """The compiled form of this kinematics (module docstring), or None: then a
        task-space controller calls the methods above from Python. The default is None; a
        subclass that overrides it must give the same numbers as its methods."""
        return None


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


@njit(cache=True, inline="always")
def rotation_error_flat(Rd, rd0, R, r0, out, o0):
    """:func:`rotation_error` compiled: ``log(R_d R^T)`` [rad] into ``out[o0:o0 + 3]``, the
    matrices row-major at ``Rd[rd0:rd0 + 9]`` and ``R[r0:r0 + 9]``. The same operations and
    branches as :func:`rotation_vector` (first order below ``theta = 1e-8``, the axis from
    ``(R + I) / 2`` within ``1e-6`` of a half turn)."""
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += Rd[rd0 + 3 * i + k] * R[r0 + 3 * j + k]
            M[i, j] = acc
    w0 = M[2, 1] - M[1, 2]  # 2 sin(theta) u
    w1 = M[0, 2] - M[2, 0]
    w2 = M[1, 0] - M[0, 1]
    sin = 0.5 * math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    theta = math.atan2(sin, 0.5 * ((M[0, 0] + M[1, 1] + M[2, 2]) - 1.0))
    if theta < 1e-8:
        out[o0], out[o0 + 1], out[o0 + 2] = 0.5 * w0, 0.5 * w1, 0.5 * w2
    elif np.pi - theta < 1e-6:
        best = 0
        for i in range(1, 3):  # the first largest diagonal entry, as np.argmax
            if 0.5 * (M[i, i] + 1.0) > 0.5 * (M[best, best] + 1.0):
                best = i
        a0 = 0.5 * (M[best, 0] + (1.0 if best == 0 else 0.0))
        a1 = 0.5 * (M[best, 1] + (1.0 if best == 1 else 0.0))
        a2 = 0.5 * (M[best, 2] + (1.0 if best == 2 else 0.0))
        norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        a0, a1, a2 = a0 / norm, a1 / norm, a2 / norm
        sign = 1.0 if a0 * w0 + a1 * w1 + a2 * w2 >= 0.0 else -1.0
        out[o0], out[o0 + 1], out[o0 + 2] = (theta * (sign * a0), theta * (sign * a1),
                                             theta * (sign * a2))
    else:
        scale = theta / (2.0 * sin)
        out[o0], out[o0 + 1], out[o0 + 2] = scale * w0, scale * w1, scale * w2


def _two_link_eval(ints, floats, q, dq, n, flags, out):
    """The closed form of :class:`TwoLinkKinematics` (``floats = (l1, l2)`` [m]) as a compiled
    kinematics: ``x``, ``J`` and ``dJ dq``, the expressions of its methods term for term."""
    l1 = floats[0]
    l2 = floats[1]
    q1 = q[0]
    q2 = q[1]
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    out[OUT_X] = l1 * c1 + l2 * c12
    out[OUT_X + 1] = l1 * s1 + l2 * s12
    out[OUT_X + 2] = 0.0
    jp, jr, dp, dr, scratch, size = out_layout(2)
    out[jp] = -l1 * s1 - l2 * s12
    out[jp + 1] = -l2 * s12
    out[jp + 2] = l1 * c1 + l2 * c12
    out[jp + 3] = l2 * c12
    out[jp + 4] = 0.0
    out[jp + 5] = 0.0
    dq1 = dq[0]
    dq2 = dq[1]
    w1 = dq1 * dq1
    w12 = (dq1 + dq2) * (dq1 + dq2)
    out[dp] = -l1 * c1 * w1 - l2 * c12 * w12
    out[dp + 1] = -l1 * s1 * w1 - l2 * s12 * w12
    out[dp + 2] = 0.0


@functools.cache
def _two_link_function():
    """The compiled :func:`_two_link_eval` (compiled, or loaded from numba's cache, on first
    use rather than at import)."""
    return cfunc(KINEMATICS_SIGNATURE, cache=True)(_two_link_eval)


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

    def compiled_handles(self) -> KinematicsHandles | None:
        """The closed form compiled (``_two_link_eval``); None with ``NUMBA_DISABLE_JIT``."""
        if config.DISABLE_JIT:
            return None
        fn = _two_link_function()
        return KinematicsHandles(address=int(fn.address), ints=np.zeros(1, dtype=np.int64),
                                 floats=np.array([self.l1, self.l2]), keep=fn)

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
