"""The velocity and acceleration estimators of the controllers' ``velocity=`` option.

Every controller of the TDC family and the baselines takes ``velocity=`` (``docs/estimators.md``):

* ``"difference"`` (default): backward differences of the measured position,
  ``dq(k) = (q(k) - q(k-1)) / dt``, ``ddq(k-1) = (dq(k) - dq(k-1)) / dt``, the paper's
  (:func:`~tdcontrol.controllers.kernels.controller_step` keeps that path as it always was);
* ``"levant"``: Levant's robust exact differentiator of second order (Levant 1998, 2003), in
  its recursive form, discretised by explicit Euler with ``substeps`` steps per sample and the
  measurement held over the sample (:func:`levant_update`);
* ``"kalman"``: a steady-state Kalman filter on a constant-acceleration (white jerk) model
  per joint, exactly discretised for the sample period (:func:`kalman_update`,
  :func:`kalman_gain`).

Both estimators read only the measured position ``q`` (model-free: no plant enters); their
``dq`` feeds the law (the sliding surface, the PD terms) and their ``ddq`` the TDE of eq. (4),
through the same optional low-pass (``accel_cutoff``) as the differenced acceleration. Their
state ``z = (position, velocity, acceleration)`` lives in the last three rows of the
controller's state array; it is zero after ``reset_state`` and seeded at the first sample
with the start-up position ``q(0)`` and zero rates.

The update functions are compiled helpers of scalars, inlined into the kernel; the rest of
the module (checks, gains) is plain Python run when a controller is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .. import _validate as v
from ..errors import ParameterError, ParameterTypeError
from .laws import sgn

__all__ = ["VELOCITY_ESTIMATORS", "EST_DIFFERENCE", "EST_LEVANT", "EST_KALMAN", "EST_ROWS",
           "LEVANT_LAMBDA", "DEFAULT_OPTIONS", "KALMAN_RATIO", "MAX_SUBSTEPS", "EstimatorSpec",
           "check_estimator", "levant_gains", "kalman_model", "kalman_gain", "levant_update",
           "kalman_update"]

#: The values of ``velocity=``, in the order of their codes (``icfg[5]`` of the kernel).
VELOCITY_ESTIMATORS = ("difference", "levant", "kalman")
EST_DIFFERENCE, EST_LEVANT, EST_KALMAN = 0, 1, 2
#: State rows of an estimator: position [rad], velocity [rad/s], acceleration [rad/s^2].
EST_ROWS = 3
#: Levant's gains of the second-order differentiator, ``lambda_2, lambda_1, lambda_0`` (the
#: position, velocity and acceleration equations): scaled by ``L^(1/3)``, ``L^(1/2)``, ``L``.
LEVANT_LAMBDA = (2.0, 1.5, 1.1)
#: The options of each estimator (``velocity_options=``) and their defaults: Levant's
#: Lipschitz constant ``L`` [rad/s^3] (a bound on ``|d^3 q / dt^3|``) and Euler steps per
#: sample; the Kalman filter's jerk spectral density ``jerk_psd`` [rad^2/s^5] and measurement
#: noise ``noise_std`` [rad, standard deviation per sample]. ``jerk_psd = None``: the value
#: that makes ``jerk_psd dt^5 / noise_std^2`` equal :data:`KALMAN_RATIO` at the controller's
#: ``dt`` (the gain depends on that ratio alone).
DEFAULT_OPTIONS = {"difference": {},
                   "levant": {"L": 1000.0, "substeps": 1},
                   "kalman": {"jerk_psd": None, "noise_std": 1e-3}}
#: The default ``jerk_psd dt^5 / noise_std^2`` of the Kalman filter: its acceleration estimate
#: has 0.22 times the noise of the double backward difference, and the TDE loop of a joint
#: stays stable up to ``mu = M_bar / M = 0.90`` (2.0 with backward differences; see
#: ``docs/estimators.md``).
KALMAN_RATIO = 1.0
#: Largest ``substeps`` of Levant's differentiator.
MAX_SUBSTEPS = 1000


@dataclass(frozen=True)
class EstimatorSpec:
    """A checked ``velocity=`` / ``velocity_options=`` pair, as the kernel takes it.

    Attributes:
        velocity: the estimator's name (one of :data:`VELOCITY_ESTIMATORS`).
        code: its kernel code (``EST_*``).
        options: its options after the defaults, JSON-able (per-joint values as lists); None
            for ``"difference"``.
        rows: the gain rows ``G_V0, G_V1, G_V2``, shape (3, n) (zero for ``"difference"``).
        substeps: Euler steps per sample (Levant's; 1 otherwise).
        state_rows: rows of state the estimator keeps (:data:`EST_ROWS`, 0 for differences).
    """

    velocity: str
    code: int
    options: dict | None
    rows: np.ndarray
    substeps: int
    state_rows: int


def check_estimator(own: str, velocity, options, n: int, dt: float) -> EstimatorSpec:
    """The :class:`EstimatorSpec` of ``velocity`` (one of :data:`VELOCITY_ESTIMATORS`) with
    ``options`` (a mapping of the estimator's options of :data:`DEFAULT_OPTIONS`, or None for
    the defaults) for ``n`` joints at the sample period ``dt`` [s].

    Raises:
        ParameterError: an unknown estimator (naming ``velocity``), an unknown option or a
            value out of range (naming it).
        ParameterTypeError: ``velocity`` is not a string, ``options`` not a mapping.
    """
    if not isinstance(velocity, str):
        raise ParameterTypeError(
            f"{own}.velocity must be one of {', '.join(map(repr, VELOCITY_ESTIMATORS))}, got "
            f"{v.fmt(velocity)}", owner=own, name="velocity", value=velocity)
    if velocity not in VELOCITY_ESTIMATORS:
        hint = v.closest(velocity, VELOCITY_ESTIMATORS)
        raise ParameterError(
            f"{own}.velocity must be one of {', '.join(map(repr, VELOCITY_ESTIMATORS))} (the "
            f"controller's velocity and acceleration estimator; a velocity sensor is "
            f"simulate(..., velocity='measured')), got {velocity!r}"
            + (f" (did you mean {hint!r}?)" if hint else ""),
            owner=own, name="velocity", value=velocity)
    code = VELOCITY_ESTIMATORS.index(velocity)
    if options is None:
        options = {}
    if not hasattr(options, "items") or not hasattr(options, "keys"):
        raise ParameterTypeError(
            f"{own}.velocity_options must be a mapping of option names to values or None, "
            f"got {v.fmt(options)}", owner=own, name="velocity_options", value=options)
    defaults = DEFAULT_OPTIONS[velocity]
    if velocity == "difference" and options:
        raise ParameterError(
            f"{own}.velocity_options applies to velocity='levant' or 'kalman'; backward "
            f"differences take none, got {v.fmt(dict(options))}", owner=own,
            name="velocity_options", value=dict(options))
    v.check_no_unknown(f"{own}.velocity_options ({velocity!r})", options, defaults,
                       what="option")
    given = {**defaults, **options}
    rows = np.zeros((3, n))
    substeps = 1
    if velocity == "difference":
        return EstimatorSpec(velocity, code, None, rows, 1, 0)
    if velocity == "levant":
        L = v.check_per_joint(own, "velocity_options['L']", given["L"], n, lo=0.0,
                              lo_open=True)
        substeps = v.check_int(own, "velocity_options['substeps']", given["substeps"], lo=1,
                               hi=MAX_SUBSTEPS)
        rows[:] = levant_gains(L)
        out = {"L": L.tolist(), "substeps": substeps}
    else:
        noise = v.check_per_joint(own, "velocity_options['noise_std']", given["noise_std"], n,
                                  lo=0.0, lo_open=True)
        if given["jerk_psd"] is None:
            jerk = KALMAN_RATIO * noise**2 / dt**5
        else:
            jerk = v.check_per_joint(own, "velocity_options['jerk_psd']", given["jerk_psd"], n,
                                     lo=0.0, lo_open=True)
        for i in range(n):
            rows[:, i] = kalman_gain(dt, jerk[i], noise[i], owner=own)
        out = {"jerk_psd": jerk.tolist(), "noise_std": noise.tolist()}
    if not np.all(np.isfinite(rows)):
        raise ParameterError(
            f"{own}.velocity_options {v.fmt(out)} give non-finite estimator gains at "
            f"dt = {v.fmt(dt)} s", owner=own, name="velocity_options", value=out)
    return EstimatorSpec(velocity, code, out, rows, substeps, EST_ROWS)


def levant_gains(L) -> np.ndarray:
    """Levant's gains for the Lipschitz constant ``L`` [rad/s^3] (per joint, shape (n,)):
    rows ``2 L^(1/3)`` [rad^(1/3)/s], ``1.5 L^(1/2)`` [rad^(1/2)/s^(3/2)], ``1.1 L``
    [rad/s^3] (:data:`LEVANT_LAMBDA`), shape (3, n)."""
    L = np.asarray(L, dtype=float)
    lam2, lam1, lam0 = LEVANT_LAMBDA
    return np.stack([lam2 * np.cbrt(L), lam1 * np.sqrt(L), lam0 * L])


def kalman_model(dt: float, jerk_psd: float, noise_std: float) -> tuple:
    """The discrete constant-acceleration model of one joint for the sample period ``dt``
    [s]: ``(F, Q, R)`` with ``x(k+1) = F x(k) + w``, ``q(k) = H x(k) + v``, ``H = [1, 0, 0]``,
    ``x = (q, dq, ddq)``; ``F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]]`` and ``Q`` the exact
    covariance of a white jerk of spectral density ``jerk_psd`` [rad^2/s^5] integrated over
    one period, ``R = noise_std^2`` [rad^2]."""
    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = jerk_psd * np.array([[dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
                             [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
                             [dt**3 / 6.0, dt**2 / 2.0, dt]])
    return F, Q, noise_std**2


def kalman_gain(dt: float, jerk_psd: float, noise_std: float, *, owner: str = "kalman_gain"
                ) -> np.ndarray:
    """The steady-state Kalman gain ``(K_q, K_dq, K_ddq)`` of :func:`kalman_model`: the
    a-priori covariance ``P`` solves the filter's discrete algebraic Riccati equation
    ``P = F P F' - F P H' (H P H' + R)^-1 H P F' + Q`` and ``K = P H' / (H P H' + R)``.

    Solved by the structure-preserving doubling algorithm on the model scaled to the sample
    period (state ``(q, dt dq, dt^2 ddq)``, noise in units of ``R``), where the gain depends on
    ``jerk_psd dt^5 / noise_std^2`` alone.

    Raises:
        ParameterError: the doubling did not converge (an extreme ratio of the noises).
    """
    ratio = jerk_psd * dt**5 / noise_std**2
    Fs = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    Qs = ratio * np.array([[1 / 20, 1 / 8, 1 / 6], [1 / 8, 1 / 3, 1 / 2], [1 / 6, 1 / 2, 1.0]])
    # The doubling of the dual (control) Riccati equation with A = F', B = H', R = 1.
    A = Fs.T.copy()
    G = np.zeros((3, 3))
    G[0, 0] = 1.0
    X = Qs.copy()
    eye = np.eye(3)
    for _ in range(200):
        W = np.linalg.solve(eye + G @ X, np.hstack([A, G]))
        WA, WG = W[:, :3], W[:, 3:]
        X_next = X + A.T @ X @ WA
        G = G + A @ WG @ A.T
        A = A @ WA
        done = np.max(np.abs(X_next - X)) <= 1e-15 * np.max(np.abs(X_next))
        X = 0.5 * (X_next + X_next.T)
        if done:
            break
    else:
        raise ParameterError(
            f"{owner}: the Kalman filter's Riccati equation did not converge for "
            f"jerk_psd = {v.fmt(jerk_psd)}, noise_std = {v.fmt(noise_std)}, dt = {v.fmt(dt)}",
            owner=owner, name="velocity_options", value={"jerk_psd": jerk_psd,
                                                         "noise_std": noise_std})
    Ks = X[:, 0] / (X[0, 0] + 1.0)
    return np.array([Ks[0], Ks[1] / dt, Ks[2] / (dt * dt)])


@njit(cache=True, inline="always")
def _wrapped(x, wrap):
    """``x`` wrapped to ``(-pi, pi]`` when ``wrap`` is set (a continuous joint): the formula
    of :func:`tdcontrol.controllers.kernels.wrap_angle` (not imported: the kernels import this
    module)."""
    if wrap != 0.0:
        return x + 2.0 * np.pi * np.floor((np.pi - x) / (2.0 * np.pi))
    return x


@njit(cache=True, inline="always")
def levant_update(z0, z1, z2, f, k0, k1, k2, dt, substeps, wrap):
    """One sample of Levant's second-order differentiator for the measurement ``f`` [rad]:
    ``substeps`` explicit Euler steps of ``h = dt / substeps`` with ``f`` held, of

    ``v0 = -k0 |z0 - f|^(2/3) sgn(z0 - f) + z1``, ``v1 = -k1 |z1 - v0|^(1/2) sgn(z1 - v0) + z2``,
    ``dz0/dt = v0``, ``dz1/dt = v1``, ``dz2/dt = -k2 sgn(z2 - v1)``

    (``k0, k1, k2 = 2 L^(1/3), 1.5 L^(1/2), 1.1 L``). On a continuous joint ``z0 - f`` and
    ``z0`` are wrapped to ``(-pi, pi]``. Returns the new ``(z0, z1, z2)``."""
    h = dt / substeps
    for _ in range(substeps):
        e0 = _wrapped(z0 - f, wrap)
        v0 = -k0 * math.pow(abs(e0), 2.0 / 3.0) * sgn(e0) + z1
        e1 = z1 - v0
        v1 = -k1 * math.sqrt(abs(e1)) * sgn(e1) + z2
        z0 = _wrapped(z0 + h * v0, wrap)
        z1 = z1 + h * v1
        z2 = z2 - h * k2 * sgn(z2 - v1)
    return z0, z1, z2


@njit(cache=True, inline="always")
def kalman_update(x0, x1, x2, f, g0, g1, g2, dt, wrap):
    """One sample of the steady-state Kalman filter for the measurement ``f`` [rad]: the
    prediction ``x- = F x`` then the correction ``x = x- + K (f - x-_0)`` with the gain
    ``K = (g0, g1, g2)`` of :func:`kalman_gain`. On a continuous joint the innovation and the
    position are wrapped to ``(-pi, pi]``. Returns the new ``(x0, x1, x2)``."""
    p0 = x0 + dt * x1 + 0.5 * dt * dt * x2
    p1 = x1 + dt * x2
    y = _wrapped(f - p0, wrap)
    return _wrapped(p0 + g0 * y, wrap), p1 + g1 * y, x2 + g2 * y
