"""Time delay estimation (eq. 4) of logged data, vectorised.

The controllers run the TDE inside their compiled step
(:func:`tdcontrol.controllers.kernels.controller_step`). This module computes the same
estimate offline, from recorded positions and applied torques: what a TDC controller with a
given ``M_bar`` and delay would have estimated on a log of a real robot, or a check of a
simulation. A test pins it to the controllers' own ``h_hat``.

.. math::
    \\hat h(t) = \\tau(t - L) - \\bar M \\ddot q(t - L)

In discrete time with sample period ``T`` and ``L = m T``: ``dq_k = (q_k - q_{k-1}) / T`` (or a
velocity measurement), ``ddq_{k-1} = (dq_k - dq_{k-1}) / T``, optionally low-passed, and
``h_hat_k = tau_{k-m} - M_bar ddq_{k-m}``; before the start ``q_{-1} = q_{-2} = q_0`` and
``tau_{-1} = 0`` (docs/reproduction.md, items 4 and 5).
"""

from __future__ import annotations

import math

import numpy as np

from . import _validate as v

__all__ = ["backward_velocity", "delayed_acceleration", "estimate"]

_OWN = "tde.estimate"


def backward_velocity(q, dt: float) -> np.ndarray:
    """``dq_k = (q_k - q_{k-1}) / dt`` [rad/s] with ``q_{-1} = q_0``; ``q`` shape (N, n)."""
    q = np.asarray(q, dtype=float)
    return np.diff(q, axis=0, prepend=q[:1]) / dt


def delayed_acceleration(dq, dt: float, accel_cutoff: float | None = None) -> np.ndarray:
    """Row ``k`` holds ``ddq_{k-1} = (dq_k - dq_{k-1}) / dt`` [rad/s^2] (zero at ``k = 0``),
    low-passed by a first-order filter of cut-off ``accel_cutoff`` [Hz] when given (exact
    discretisation, ``alpha = 1 - exp(-2 pi f_c dt)``, filter state zero at the start)."""
    dq = np.asarray(dq, dtype=float)
    raw = np.diff(dq, axis=0, prepend=dq[:1]) / dt
    if accel_cutoff is None:
        return raw
    alpha = 1.0 - math.exp(-2.0 * math.pi * accel_cutoff * dt)
    out = np.empty_like(raw)
    state = np.zeros(raw.shape[1])
    for k in range(raw.shape[0]):  # a recursion: one pass, offline
        state = state + alpha * (raw[k] - state)
        out[k] = state
    return out


def estimate(q, tau, dt: float, M_bar, *, L: float | None = None, dq=None,
             accel_cutoff: float | None = None) -> np.ndarray:
    """The TDE ``h_hat`` [N m] at every sample of a log, eq. (4).

    Args:
        q: measured positions [rad], shape (N, n), one row per control sample.
        tau: torques actually applied at those samples [N m], shape (N, n).
        dt: sample period [s].
        M_bar: the constant inertia estimate [kg m^2]: scalar, per joint, or SPD (n, n).
        L: delay [s] (seconds, not samples), 1 to 10 sample periods; default one sample.
        dq: measured velocities [rad/s], shape (N, n); default backward differences of ``q``.
        accel_cutoff: low-pass cut-off [Hz] on the acceleration estimate, or None.

    Returns:
        ``h_hat``, shape (N, n).
    """
    dt = v.check_number(_OWN, "dt", dt, lo=0.0, lo_open=True)
    q = v.check_array(_OWN, "q", q, (None, None))
    n_samples, n = q.shape
    tau = v.check_array(_OWN, "tau", tau, (n_samples, n))
    M = v.check_mass_matrix(_OWN, "M_bar", M_bar, n)
    m = 1 if L is None else v.check_delay_samples(_OWN, L, dt)
    if accel_cutoff is not None:
        accel_cutoff = v.check_number(_OWN, "accel_cutoff", accel_cutoff, lo=0.0, lo_open=True)
    velocity = backward_velocity(q, dt) if dq is None else v.check_array(
        _OWN, "dq", dq, (n_samples, n))
    acc = delayed_acceleration(velocity, dt, accel_cutoff)
    # ddq(k - m) is acc[k - m + 1]; tau(k - m) is tau[k - m]; both zero before the start.
    acc_delayed = np.zeros_like(acc)
    acc_delayed[m - 1:] = acc[: n_samples - m + 1]
    tau_delayed = np.zeros_like(tau)
    tau_delayed[m:] = tau[: n_samples - m]
    return tau_delayed - acc_delayed @ M.T
