"""End-effector (Cartesian) trajectories ``x_d(t)`` [m], and the joint reference of one.

A Cartesian trajectory is a :class:`~tdcontrol.trajectories.Trajectory` with ``n = 3``
components, the end effector's ``(x, y, z)`` in the world frame: positions [m], velocities
[m/s], accelerations [m/s^2]. Via points with quintic timing are
:class:`~tdcontrol.trajectories.QuinticViaPoints` with points of shape (m, 3); this module adds
:class:`Circle`, :class:`Line`, :class:`JointImage` (the image of a joint trajectory under the
forward kinematics) and :func:`joint_reference` (inverse kinematics computed once, before a
run, for a joint-space controller to track a Cartesian path).

Example:
    >>> circle = Circle(center=[0.5, 0.0, 0.4], radius=0.05, frequency=0.5, duration=10.0)
    >>> x_d, dx_d, ddx_d = circle.sample(np.linspace(0.0, 10.0, 1001))
    >>> x_d.shape
    (1001, 3)
"""

from __future__ import annotations

import math

import numpy as np

from . import _validate as v
from .errors import ParameterError, ParameterTypeError
from .kinematics import Kinematics, damped_pinv
from .trajectories import QuinticViaPoints, SampledTrajectory, Trajectory

__all__ = ["Circle", "Line", "JointImage", "joint_reference", "REACH_TOLERANCE"]


def _unit(owner: str, name: str, value) -> np.ndarray:
    u = v.check_array(owner, name, value, (3,))
    norm = float(np.linalg.norm(u))
    if norm == 0.0:
        v.reject(owner, name, "be a non-zero vector", u)
    return u / norm


class Circle(Trajectory):
    """A circle in a plane, run at a constant frequency after a smooth start.

    .. math::
        x_d(t) = c + r\\,(\\cos\\theta(t)\\,u + \\sin\\theta(t)\\,w)

    with ``u``, ``w`` orthonormal in the plane. The angle's rate rises from 0 to
    ``omega = 2 pi f`` over ``ramp`` seconds along the quintic smoothstep
    ``sigma(p) = 10 p^3 - 15 p^4 + 6 p^5``, ``p = t / ramp`` (so the reference starts at rest at
    ``c + r u`` with zero acceleration, and its jerk is bounded), then stays at ``omega``.

    Args:
        center: ``c`` [m], shape (3,).
        radius: ``r`` [m], > 0.
        frequency: ``f`` [Hz], > 0 (revolutions per second).
        duration: how long the trajectory is specified [s], > 0.
        u, w: two directions spanning the plane (``w`` is made orthogonal to ``u``); default
            the horizontal x-y plane. The sense of rotation is from ``u`` towards ``w``.
        ramp: the start-up time [s], >= 0 (0: start at full speed).
    """

    _ARGS = ("center", "radius", "frequency", "duration", "u", "w", "ramp")

    def __init__(self, center, radius, frequency, duration, *, u=(1.0, 0.0, 0.0),
                 w=(0.0, 1.0, 0.0), ramp=1.0):
        own = "Circle"
        self.center = v.check_array(own, "center", center, (3,))
        self.radius = v.check_number(own, "radius", radius, lo=0.0, lo_open=True)
        self.frequency = v.check_number(own, "frequency", frequency, lo=0.0, lo_open=True)
        self._duration = v.check_number(own, "duration", duration, lo=0.0, lo_open=True)
        self.ramp = v.check_number(own, "ramp", ramp, lo=0.0)
        self.u = _unit(own, "u", u)
        w = v.check_array(own, "w", w, (3,))
        w = w - (w @ self.u) * self.u
        self.w = _unit(own, "w (its part orthogonal to u)", w)
        self.n = 3

    @property
    def duration(self) -> float:
        return self._duration

    def _angle(self, t):
        """``theta``, its rate and its acceleration at ``t``."""
        om = 2.0 * math.pi * self.frequency
        T = self.ramp
        if T == 0.0:
            return om * t, np.full_like(t, om), np.zeros_like(t)
        p = np.clip(t / T, 0.0, 1.0)
        sigma = 10 * p**3 - 15 * p**4 + 6 * p**5
        integral = 2.5 * p**4 - 3 * p**5 + p**6  # of sigma over [0, p]; 1/2 at p = 1
        dsigma = (30 * p**2 - 60 * p**3 + 30 * p**4) / T
        theta = np.where(t < T, om * T * integral, om * (t - 0.5 * T))
        return theta, om * sigma, om * np.where(t < T, dsigma, 0.0)

    def _sample(self, t):
        t = np.maximum(t, 0.0)
        th, dth, ddth = self._angle(t)
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        radial = c * self.u + s * self.w
        tangent = -s * self.u + c * self.w
        r = self.radius
        x = self.center + r * radial
        dx = r * dth[:, None] * tangent
        ddx = r * ddth[:, None] * tangent - r * (dth**2)[:, None] * radial
        return x, dx, ddx

    def to_dict(self) -> dict:
        return {"kind": "Circle", "center": self.center.tolist(), "radius": self.radius,
                "frequency": self.frequency, "duration": self._duration,
                "u": self.u.tolist(), "w": self.w.tolist(), "ramp": self.ramp}

    def __repr__(self):
        return (f"Circle(center={v.fmt(self.center)}, radius={self.radius:g}, "
                f"frequency={self.frequency:g}, duration={self._duration:g})")


class Line(QuinticViaPoints):
    """A straight line from ``start`` to ``end`` [m] between ``t0`` and ``t1`` [s] with
    quintic timing (at rest at both ends), held before and after."""

    def __init__(self, start, end, t0: float, t1: float):
        own = "Line"
        start = v.check_array(own, "start", start, (3,))
        end = v.check_array(own, "end", end, (3,))
        super().__init__([t0, t1], np.stack([start, end]))


class JointImage(Trajectory):
    """The end-effector path that a joint trajectory traces: ``x_d = x(q_d)``,
    ``dx_d = J(q_d) dq_d``, ``ddx_d = J(q_d) ddq_d + dJ(q_d, dq_d) dq_d``.

    Args:
        trajectory: the joint trajectory (``n`` joints).
        kinematics: the arm's kinematics (``n`` joints).
    """

    def __init__(self, trajectory: Trajectory, kinematics: Kinematics):
        own = "JointImage"
        if not isinstance(trajectory, Trajectory):
            v.reject(own, "trajectory", "be a Trajectory", trajectory, ParameterTypeError)
        if not isinstance(kinematics, Kinematics):
            v.reject(own, "kinematics", "be a Kinematics", kinematics, ParameterTypeError)
        if trajectory.n != kinematics.n:
            v.reject(own, "trajectory", f"have n = {kinematics.n} joints like the kinematics",
                     trajectory.n, v.ShapeError)
        self.trajectory = trajectory
        self.kinematics = kinematics
        self.n = 3

    @property
    def duration(self) -> float:
        return self.trajectory.duration

    def _sample(self, t):
        q, dq, ddq = self.trajectory.sample(t)
        kin = self.kinematics
        x = kin.positions(q)
        dx = np.empty_like(x)
        ddx = np.empty_like(x)
        for i in range(len(t)):
            J = kin.jacobian(q[i])
            dx[i] = J @ dq[i]
            ddx[i] = J @ ddq[i] + kin.jacobian_dot_qdot(q[i], dq[i])
        return x, dx, ddx

    def to_dict(self) -> dict:
        return {"kind": "JointImage", "trajectory": self.trajectory.to_dict(),
                "kinematics": repr(self.kinematics)}

    def __repr__(self):
        return f"JointImage({self.trajectory!r}, {self.kinematics!r})"


#: How far [m] the end effector may stay from the path after the Newton corrections of
#: :func:`joint_reference` before the point counts as out of reach.
REACH_TOLERANCE = 1e-5


def joint_reference(kinematics: Kinematics, trajectory: Trajectory, q0, t, *,
                    damping: float = 1e-3, posture_gain: float = 1.0,
                    iterations: int = 3, tolerance: float = REACH_TOLERANCE
                    ) -> SampledTrajectory:
    """A joint reference that puts the end effector on ``trajectory``: inverse kinematics,
    computed once on the time grid ``t`` before a run.

    From ``q0``, sample by sample: a resolved-rate predictor
    ``q <- q + dt (J+ dx_d + (I - J+ J) k0 (q0 - q))`` (the nullspace term pulls a redundant
    arm back towards ``q0``), then ``iterations`` Newton corrections
    ``q <- q + J+ (x_d - x(q))`` onto ``x_d(t_k)``. ``dq_d`` and ``ddq_d`` are the
    second-order differences of ``q_d`` on the grid (``SampledTrajectory``). Only the position
    components of the kinematics' ``task_axes`` are matched.

    Args:
        kinematics: the arm's kinematics. trajectory: a Cartesian trajectory (``n = 3``) [m].
        q0: the start configuration [rad], shape (n,); its end effector should lie near
            ``x_d(t[0])``.
        t: the time grid [s], shape (N,), strictly increasing, N >= 3 (the run's samples).
        damping: ``lambda`` [m] of the damped least-squares inverse.
        posture_gain: ``k0`` [1/s] of the nullspace pull back to ``q0``.
        iterations: Newton corrections per sample, >= 1.
        tolerance: [m], > 0: the largest distance between the end effector and ``x_d(t_k)``
            after the corrections (:data:`REACH_TOLERANCE` by default); a sample farther away
            is out of reach.

    Returns:
        A :class:`~tdcontrol.trajectories.SampledTrajectory`.

    Raises:
        ParameterError: a point of the path is out of reach of the arm (the message names the
            first such sample, its time and its point; the corrections would otherwise wind
            the joints ever further), or the kinematics returned a non-finite value.
    """
    own = "joint_reference"
    if not isinstance(kinematics, Kinematics):
        v.reject(own, "kinematics", "be a Kinematics", kinematics, ParameterTypeError)
    if not isinstance(trajectory, Trajectory) or trajectory.n != 3:
        v.reject(own, "trajectory", "be a Cartesian Trajectory with n = 3", trajectory,
                 ParameterTypeError)
    n = kinematics.n
    q = v.check_array(own, "q0", q0, (n,)).copy()
    t = v.check_array(own, "t", t, (None,))
    damping = v.check_number(own, "damping", damping, lo=0.0)
    posture_gain = v.check_number(own, "posture_gain", posture_gain, lo=0.0)
    iterations = v.check_int(own, "iterations", iterations, lo=1, hi=1000)
    tolerance = v.check_number(own, "tolerance", tolerance, lo=0.0, lo_open=True)
    if t.size < 3 or not np.all(np.diff(t) > 0.0):
        v.reject(own, "t", "be strictly increasing with at least 3 samples", t)
    ax = list(kinematics.task_axes)
    x_d, dx_d, _ = trajectory.sample(t)
    home = q.copy()
    qs = np.empty((t.size, n))
    for k in range(t.size):
        with np.errstate(all="ignore"):  # a non-finite step is reported below
            if k > 0:
                J = kinematics.jacobian(q)[ax]
                P = damped_pinv(J, damping)
                null = posture_gain * (home - q)
                q = q + (t[k] - t[k - 1]) * (P @ dx_d[k - 1, ax] + null - P @ (J @ null))
            for _ in range(iterations):
                J = kinematics.jacobian(q)[ax]
                q = q + damped_pinv(J, damping) @ (x_d[k, ax] - kinematics.position(q)[ax])
            miss = float(np.linalg.norm(x_d[k, ax] - kinematics.position(q)[ax])) \
                if np.all(np.isfinite(q)) else float("nan")
        if not miss <= tolerance:
            where = (f"at t = {v.fmt(t[k])} s (sample {k}), x_d = {v.fmt(x_d[k, ax])} m")
            if not np.isfinite(miss):
                raise ParameterError(
                    f"{own}: the inverse kinematics left floating-point range {where}",
                    owner=own, name="trajectory", value=x_d[k])
            raise ParameterError(
                f"{own}.trajectory must stay within reach of the arm; {where} is out of "
                f"reach: the closest the end effector came is {v.fmt(miss)} m away (tolerance "
                f"{v.fmt(tolerance)} m); shorten or move the path", owner=own,
                name="trajectory", value=x_d[k])
        qs[k] = q
    return SampledTrajectory(t, qs)
