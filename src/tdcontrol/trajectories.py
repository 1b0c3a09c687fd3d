"""Reference trajectories ``q_d(t)`` for ``n`` joints, with their first two derivatives.

A trajectory is sampled once on the whole time grid before the compiled simulation loop runs, so
every class here evaluates a whole array of times at once (no Python loop over samples).

All positions are in [rad], velocities in [rad/s], accelerations in [rad/s^2] and times in [s].
Outside the time span they are given for, the via-point and sampled trajectories hold their
first or last position with zero velocity and acceleration; :attr:`Trajectory.duration` and
:meth:`Trajectory.covers` tell whether a run stays within the span that was actually specified.

Example:
    >>> traj = QuinticViaPoints([0.0, 2.0, 6.0], [[0.0, 0.0], [0.5, -0.2], [0.0, 0.3]])
    >>> q_d, dq_d, ddq_d = traj.sample(np.linspace(0.0, 6.0, 601))
    >>> q_d.shape
    (601, 2)
"""

from __future__ import annotations

import hashlib
import inspect
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from . import _validate as v
from ._memo import RecentResults
from .errors import ParameterError, ParameterTypeError, ShapeError

__all__ = [
    "Trajectory",
    "QuinticViaPoints",
    "PiecewiseLinear",
    "Sinusoid",
    "SampledTrajectory",
    "GridSamples",
    "sample_grid",
]

# Relative slack of ``covers``: a run's end time k * dt carries rounding error, and a trajectory
# given up to exactly that time must still count as covering it.
_COVER_RTOL = 1e-9


_reject = v.reject  # the standard "<owner>.<name> must ..." message


def _reject_shape(owner: str, name: str, expected: str, value, shape: tuple):
    raise ShapeError(f"{v.label(owner, name)}: expected {expected}, got shape {shape}",
                     owner=owner, name=name, value=value)


def _ndim(value) -> int:
    """``np.ndim`` of a raw argument, or -1 when it is not array-like (the checker reports it)."""
    try:
        return int(np.ndim(value))
    except (TypeError, ValueError):
        return -1


def _check_times(owner: str, name: str, value, min_len: int, why: str = "") -> np.ndarray:
    """A finite, strictly increasing 1-D time array [s] with at least ``min_len`` entries."""
    arr = v.check_array(owner, name, value, (None,))
    if arr.size < min_len:
        _reject(owner, name, f"have at least {min_len} entries{why}", arr)
    if np.any(np.diff(arr) <= 0.0):
        _reject(owner, name, "be strictly increasing", arr)
    return arr


def _check_rows(owner: str, name: str, value, m: int) -> np.ndarray:
    """``m`` rows of joint values: shape (m, n) with n >= 1, or shape (m,) meaning n = 1."""
    if _ndim(value) == 1:
        return v.check_array(owner, name, value, (m,))[:, None]
    arr = v.check_array(owner, name, value, (m, None))
    if arr.shape[1] == 0:
        _reject_shape(owner, name, f"shape ({m}, n) with n >= 1", value, arr.shape)
    return arr


_frozen = v.frozen  # C-contiguous, read-only float64


class Trajectory(ABC):
    """A desired joint trajectory ``q_d(t)`` [rad] for ``n`` joints.

    Subclasses implement :meth:`_sample` (a 1-D array of times in, three ``(N, n)`` arrays out),
    :attr:`duration` and :meth:`to_dict`; :meth:`sample` does the argument checks and the
    scalar / array handling for them.

    Attributes:
        n: number of joints.
    """

    #: Number of joints.
    n: int

    @property
    @abstractmethod
    def duration(self) -> float:
        """The last time [s] the trajectory is specified for, or ``math.inf`` if it is
        specified for all time. After it the trajectory holds its final position."""

    @abstractmethod
    def _sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, dq_d, ddq_d)`` at finite times ``t`` [s] of shape (N,); each shape (N, n)."""

    @abstractmethod
    def to_dict(self) -> dict:
        """A plain JSON-able description: ``{"kind": <class name>, <argument>: <value>, ...}``.

        :meth:`Trajectory.from_dict` rebuilds the trajectory from it.
        """

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired position, velocity and acceleration at the times ``t``.

        Args:
            t: a time [s], or an array of times of shape (N,) in any order.

        Returns:
            ``(q_d, dq_d, ddq_d)`` in [rad], [rad/s], [rad/s^2]. Each has shape (N, n) for an
            array ``t`` and shape (n,) for a scalar ``t``.

        Raises:
            ParameterTypeError: ``t`` is not a number or an array of numbers.
            ShapeError: ``t`` is not a scalar or 1-D.
            ParameterError: ``t`` contains NaN or infinity.
        """
        owner = f"{type(self).__name__}.sample"
        if _ndim(t) == 0:
            x = v.check_number(owner, "t", t)
            q, dq, ddq = self._sample(np.array([x]))
            return q[0], dq[0], ddq[0]
        return self._sample(v.check_array(owner, "t", t, (None,)))

    def covers(self, duration) -> bool:
        """Whether a run from t = 0 to ``duration`` [s] stays within :attr:`duration`.

        A relative slack of 1e-9 absorbs the rounding of an end time computed as ``N * dt``.
        Before its first via point a trajectory holds its first position; that counts as covered.
        """
        d = v.check_number(f"{type(self).__name__}.covers", "duration", duration, lo=0.0)
        return self.duration >= d - _COVER_RTOL * max(1.0, d)

    @staticmethod
    def from_dict(data) -> Trajectory:
        """Rebuild a trajectory from the output of :meth:`to_dict`.

        Raises:
            ParameterTypeError: ``data`` is not a mapping.
            ParameterError: unknown ``kind`` or unknown argument names (with the closest valid
                one), or any error of the trajectory's constructor.
        """
        owner = "Trajectory.from_dict"
        if not isinstance(data, Mapping):
            _reject(owner, "data", "be a mapping with a 'kind' key", data, ParameterTypeError)
        kinds = {cls.__name__: cls for cls in _KINDS}
        kind = v.check_choice(owner, "kind", data.get("kind"), kinds)
        args = {key: val for key, val in data.items() if key != "kind"}
        v.check_no_unknown(kind, args, kinds[kind]._ARGS, "argument")
        required = [name for name, par in inspect.signature(kinds[kind]).parameters.items()
                    if par.default is inspect.Parameter.empty
                    and par.kind not in (par.VAR_POSITIONAL, par.VAR_KEYWORD)]
        missing = [name for name in required if name not in args]
        if missing:
            raise ParameterError(
                f"{owner}: {kind} is missing {', '.join(map(repr, missing))}; it needs "
                f"{', '.join(map(repr, required))}", owner=owner, name=missing[0], value=data)
        return kinds[kind](**args)


class _ViaPoints(Trajectory):
    """Shared argument handling of the trajectories defined by via points."""

    _ARGS = ("times", "points")

    def __init__(self, times, points):
        owner = type(self).__name__
        self.times = _frozen(_check_times(owner, "times", times, 2))
        self.points = _frozen(_check_rows(owner, "points", points, self.times.size))
        self.n = int(self.points.shape[1])

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def to_dict(self) -> dict:
        return {"kind": type(self).__name__, "times": self.times.tolist(),
                "points": self.points.tolist()}

    def __repr__(self):
        return f"{type(self).__name__}(n={self.n}, times={v.fmt(self.times)})"

    def _segments(self, t: np.ndarray):
        """Where the times ``t`` [s], shape (N,), fall among the via points: ``(idx, s, step,
        span)`` with the segment index ``idx`` (clipped to the first / last segment), the local
        phase ``s`` in [0, 1] (clipped, so that times outside the via points land on an end
        point) and the segment's length ``span`` [s], both shape (N, 1), and its ``step =
        points[idx+1] - points[idx]`` [rad], shape (N, n)."""
        times = self.times
        # side="right": a time exactly on an interior via point belongs to the segment it starts,
        # which gives the right-sided value at a corner.
        idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
        span = times[idx + 1] - times[idx]
        s = np.clip((t - times[idx]) / span, 0.0, 1.0)
        step = np.diff(self.points, axis=0)[idx]
        return idx, s[:, None], step, span[:, None]


class QuinticViaPoints(_ViaPoints):
    """Fifth-order polynomial segments through via points, at rest at every via point.

    On the segment from ``times[i]`` to ``times[i+1]`` (length ``T``, phase ``s = (t -
    times[i]) / T``, step ``D = points[i+1] - points[i]``):

    .. math::

        q_d = p_i + D\\,(10 s^3 - 15 s^4 + 6 s^5), \\quad
        \\dot q_d = \\frac{D}{T}\\,30 s^2 (1 - s)^2, \\quad
        \\ddot q_d = \\frac{D}{T^2}\\,60 s (1 - s)(1 - 2 s).

    Velocity and acceleration vanish at both ends of every segment, so position, velocity and
    acceleration are continuous everywhere; the jerk jumps at the via points. The peak velocity
    of a segment is ``15/8 * D / T``, at its midpoint. Before ``times[0]`` the trajectory holds
    ``points[0]`` and after ``times[-1]`` it holds ``points[-1]``, at rest.

    Args:
        times: via-point times [s], shape (m,), strictly increasing, m >= 2.
        points: via-point positions [rad], shape (m, n); shape (m,) means one joint.

    Raises:
        ParameterTypeError: an argument is not numeric.
        ShapeError: ``times`` is not 1-D or ``points`` does not have m rows.
        ParameterError: NaN or infinity, fewer than 2 via points, or times not strictly
            increasing.
    """

    def _sample(self, t):
        idx, s, step, span = self._segments(t)
        one_s = 1.0 - s
        q = self.points[idx] + step * (s**3 * (10.0 + s * (-15.0 + 6.0 * s)))
        dq = step / span * (30.0 * s**2 * one_s**2)
        ddq = step / span**2 * (60.0 * s * one_s * (1.0 - 2.0 * s))
        return q, dq, ddq


class PiecewiseLinear(_ViaPoints):
    """Straight lines between via points (for instance triangle waves).

    The velocity is constant on each segment and takes its right-sided value at a via point:
    at ``times[i]`` it is the slope of the segment starting there, and it is zero before
    ``times[0]`` and from ``times[-1]`` on, where the end positions are held. The acceleration is
    zero everywhere (the impulses at the corners are left out), so a controller tracking this
    reference sees velocity steps at the corners. The arguments are checked as those of
    :class:`QuinticViaPoints`, with the same errors.

    Args:
        times: via-point times [s], shape (m,), strictly increasing, m >= 2.
        points: via-point positions [rad], shape (m, n); shape (m,) means one joint.
    """

    def _sample(self, t):
        idx, s, step, span = self._segments(t)
        q = self.points[idx] + step * s
        inside = (t >= self.times[0]) & (t < self.times[-1])
        slope = step / span
        dq = np.where(inside[:, None], slope, 0.0)
        return q, dq, np.zeros_like(q)


class Sinusoid(Trajectory):
    """``q_d = offset + amplitude * sin(2 pi frequency t + phase)``, per joint, for all time.

    .. math::

        q_d = c + A \\sin(\\omega t + \\varphi), \\quad
        \\dot q_d = A \\omega \\cos(\\omega t + \\varphi), \\quad
        \\ddot q_d = -A \\omega^2 \\sin(\\omega t + \\varphi), \\quad \\omega = 2 \\pi f.

    Each argument is a scalar (the same for every joint) or a vector of shape (n,).

    Args:
        amplitude: ``A`` [rad], >= 0.
        frequency: ``f`` [Hz], >= 0.
        phase: ``phi`` [rad].
        offset: ``c`` [rad].
        n: number of joints. When omitted it is the length of the first vector argument, or 1
            when every argument is a scalar.

    Raises:
        ParameterTypeError: an argument is not numeric, or ``n`` is not an integer.
        ShapeError: vector arguments of different lengths, or not matching ``n``.
        ParameterError: NaN or infinity, a negative amplitude or frequency, or ``n`` < 1.
    """

    _ARGS = ("amplitude", "frequency", "phase", "offset", "n")

    def __init__(self, amplitude, frequency, phase=0.0, offset=0.0, *, n=None):
        owner = "Sinusoid"
        given = {"amplitude": amplitude, "frequency": frequency, "phase": phase,
                 "offset": offset}
        if n is None:
            n = 1
            for name, value in given.items():
                if _ndim(value) >= 1:
                    n = int(np.shape(value)[0])
                    if n == 0:
                        _reject_shape(owner, name, "a scalar or a non-empty vector", value,
                                      np.shape(value))
                    break
        else:
            n = v.check_joints(owner, n)
        self.n = n
        self.amplitude = v.check_per_joint(owner, "amplitude", amplitude, n, lo=0.0)
        self.frequency = v.check_per_joint(owner, "frequency", frequency, n, lo=0.0)
        self.phase = v.check_per_joint(owner, "phase", phase, n)
        self.offset = v.check_per_joint(owner, "offset", offset, n)

    @property
    def duration(self) -> float:
        return math.inf

    def _sample(self, t):
        omega = 2.0 * np.pi * self.frequency
        arg = t[:, None] * omega + self.phase
        sin, cos = np.sin(arg), np.cos(arg)
        q = self.offset + self.amplitude * sin
        dq = (self.amplitude * omega) * cos
        ddq = -(self.amplitude * omega**2) * sin
        return q, dq, ddq

    def to_dict(self) -> dict:
        return {"kind": "Sinusoid", "amplitude": self.amplitude.tolist(),
                "frequency": self.frequency.tolist(), "phase": self.phase.tolist(),
                "offset": self.offset.tolist(), "n": self.n}

    def __repr__(self):
        return (f"Sinusoid(amplitude={v.fmt(self.amplitude)}, frequency="
                f"{v.fmt(self.frequency)}, phase={v.fmt(self.phase)}, "
                f"offset={v.fmt(self.offset)})")


class SampledTrajectory(Trajectory):
    """A trajectory given as samples, for instance recorded or planned elsewhere.

    Between samples ``q``, ``dq`` and ``ddq`` are each interpolated linearly (so the three are
    only approximately consistent between samples; sample finely). A missing ``dq`` is
    ``np.gradient(q, t)`` and a missing ``ddq`` is ``np.gradient(dq, t)``, both with second-order
    accurate edges, which is exact for polynomials up to degree 2. Before ``t[0]`` and after
    ``t[-1]`` the first / last position is held with zero velocity and acceleration.

    Args:
        t: sample times [s], shape (N,), strictly increasing; N >= 2, or N >= 3 when ``dq`` or
            ``ddq`` has to be derived.
        q: positions [rad], shape (N, n); shape (N,) means one joint.
        dq: velocities [rad/s], same shape as ``q``, or None to derive them.
        ddq: accelerations [rad/s^2], same shape as ``q``, or None to derive them.

    Raises:
        ParameterTypeError: an argument is not numeric.
        ShapeError: ``t`` is not 1-D or an array does not have N rows and n columns.
        ParameterError: NaN or infinity, too few samples, or ``t`` not strictly increasing.
    """

    _ARGS = ("t", "q", "dq", "ddq")

    def __init__(self, t, q, dq=None, ddq=None):
        owner = "SampledTrajectory"
        derive = dq is None or ddq is None
        why = " (to derive dq and ddq with np.gradient)" if derive else ""
        self.t = _frozen(_check_times(owner, "t", t, 3 if derive else 2, why))
        size = self.t.size
        self.q = _frozen(_check_rows(owner, "q", q, size))
        self.n = int(self.q.shape[1])
        self._given = {"dq": dq is not None, "ddq": ddq is not None}
        self.dq = _frozen(np.gradient(self.q, self.t, axis=0, edge_order=2) if dq is None
                          else self._like_q(owner, "dq", dq))
        self.ddq = _frozen(np.gradient(self.dq, self.t, axis=0, edge_order=2) if ddq is None
                           else self._like_q(owner, "ddq", ddq))

    def _like_q(self, owner: str, name: str, value) -> np.ndarray:
        arr = _check_rows(owner, name, value, self.t.size)
        if arr.shape != self.q.shape:
            _reject_shape(owner, name, f"shape {self.q.shape} like q", value, np.shape(value))
        return arr

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def _sample(self, t):
        grid = self.t
        idx = np.clip(np.searchsorted(grid, t, side="right") - 1, 0, grid.size - 2)
        w = np.clip((t - grid[idx]) / (grid[idx + 1] - grid[idx]), 0.0, 1.0)[:, None]

        def lerp(a):
            return a[idx] + w * (a[idx + 1] - a[idx])

        # Holding the end positions means the derivatives are zero out there, whatever the
        # samples at the ends say.
        inside = ((t >= grid[0]) & (t <= grid[-1]))[:, None]
        return (lerp(self.q), np.where(inside, lerp(self.dq), 0.0),
                np.where(inside, lerp(self.ddq), 0.0))

    def to_dict(self) -> dict:
        # Derived derivatives are recorded as None so the record shows what the user supplied.
        return {"kind": "SampledTrajectory", "t": self.t.tolist(), "q": self.q.tolist(),
                "dq": self.dq.tolist() if self._given["dq"] else None,
                "ddq": self.ddq.tolist() if self._given["ddq"] else None}

    def __repr__(self):
        return (f"SampledTrajectory(n={self.n}, {self.t.size} samples from "
                f"{self.t[0]:g} s to {self.t[-1]:g} s)")


_KINDS = (QuinticViaPoints, PiecewiseLinear, Sinusoid, SampledTrajectory)

#: The arrays that define each built-in kind, by attribute name: its value for the memo of
#: :func:`sample_grid` (all of them are frozen when the trajectory is made).
_DEFINING = {QuinticViaPoints: ("times", "points"), PiecewiseLinear: ("times", "points"),
             Sinusoid: ("amplitude", "frequency", "phase", "offset"),
             SampledTrajectory: ("t", "q", "dq", "ddq")}


class GridSamples(NamedTuple):
    """A trajectory sampled on the grid ``t = k dt``, ``k = 0 .. steps``; every array is
    read-only (it may be shared with other runs).

    Attributes:
        t: the grid [s], shape (steps + 1,).
        q_d, dq_d, ddq_d: [rad], [rad/s], [rad/s^2], each shape (steps + 1, n), contiguous.
        ref: the three stacked per sample, shape (steps + 1, 3, n): the layout of the
            compiled loop's reference.
    """

    t: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray
    ref: np.ndarray


# The memo of sample_grid: the few most recent grids, bounded in bytes so that long runs do
# not pin their references.
_GRID_MEMO_BYTES = 64 * 2**20
_GRID_MEMO = RecentResults(16, max_bytes=_GRID_MEMO_BYTES,
                           nbytes=lambda samples: sum(a.nbytes for a in samples))


def _value_key(trajectory: Trajectory):
    """A hashable key equal for two trajectories of the same built-in kind with the same
    arrays (bit for bit), or None for other kinds (user subclasses may hold anything)."""
    names = _DEFINING.get(type(trajectory))
    if names is None:
        return None
    digest = hashlib.blake2b(digest_size=16)
    for name in names:
        arr = getattr(trajectory, name)
        digest.update(repr(arr.shape).encode())
        digest.update(arr.tobytes())
    return type(trajectory).__name__, trajectory.n, digest.digest()


def sample_grid(trajectory: Trajectory, steps: int, dt: float) -> GridSamples:
    """``trajectory`` sampled at ``t = k dt``, ``k = 0 .. steps`` (:class:`GridSamples`).

    A sampled trajectory is a pure function of the trajectory and the grid, so the samples of
    the built-in kinds are memoised by value (the kind, its arrays, ``steps`` and ``dt``): a
    run that repeats a reference does not sample it again. The arrays returned are read-only
    and the same bits as :meth:`Trajectory.sample` on the grid.

    Args:
        trajectory: any :class:`Trajectory`.
        steps: number of sample periods, >= 0 (the grid has ``steps + 1`` times).
        dt: the sample period [s], > 0.
    """
    key = _value_key(trajectory)
    if key is not None:
        key = (key, int(steps), float(dt))
        hit = _GRID_MEMO.get(key)
        if hit is not None:
            return hit
    t = np.arange(steps + 1) * dt
    q_d, dq_d, ddq_d = (np.ascontiguousarray(x) for x in trajectory.sample(t))
    ref = np.ascontiguousarray(np.stack([q_d, dq_d, ddq_d], axis=1))
    samples = GridSamples(t, q_d, dq_d, ddq_d, ref)
    for arr in samples:
        arr.setflags(write=False)
    size = sum(arr.nbytes for arr in samples)
    if key is not None and size <= _GRID_MEMO_BYTES:
        _GRID_MEMO.put(key, samples)
    return samples
