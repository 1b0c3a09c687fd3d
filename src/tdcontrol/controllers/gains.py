"""Default gains for any sample period: the paper's values at 1 ms and one rule to move them.

The paper tunes every law for a sample period ``T = 1 ms`` (section 4.2). At a longer period the
same absolute gains ask the sampled loop for a bandwidth it cannot deliver: the TDE of eq. (4)
lags the arm by one sample, and the robust terms switch once per sample. The rule here keeps the
closed loop of eq. (15) the paper's, only slower in time.

**Time scale.** Writing ``t = T_s t'`` (and, optionally, ``e = eps e'``) turns the error dynamics
with the gains below into the paper's in the primed variables:

.. math::
    k = k_p\\,\\varepsilon^{1-a} T_s^{a},\\quad \\rho_1 = \\rho_{1p}/T_s^2,\\quad
    \\rho_2, K_{min}, K_{max} = (\\cdot)_p\\,\\varepsilon/T_s^2,\\quad
    \\eta = \\eta_p\\,\\varepsilon/T_s^3,\\quad \\varphi, \\Delta = (\\cdot)_p\\,\\varepsilon,
    \\quad k_p = k_{p,p}/T_s^2,\\quad k_d = k_{d,p}/T_s,

with ``a`` and ``beta`` unchanged (:func:`scale_gains`).

**The rule for a sample period** ``dt`` (:func:`time_scale_for_dt`):

.. math:: T_s(dt) = \\max(1,\\ dt / T_{knee}),\\qquad T_{knee} = 10\\ \\mathrm{ms}

and, for a law without a robust term (TDC: the TDE error is rejected by the linear feedback
alone), also ``T_s >= omega_p / omega_TDE``: the closed loop no faster than the TDE's own
bandwidth ``omega_TDE = -ln(r) / dt`` (``r`` the spectral radius of the sampled TDE loop,
:meth:`tdcontrol.analysis.LoopPoles.bandwidth`, from ``M_bar``, the velocity estimator and the
latency), with ``omega_p`` = :data:`PAPER_BANDWIDTH`. A TDC loop faster than its TDE is not
what eq. (6) assumes: on the paper's arm with ``M_bar = 0.05 I`` (``omega_TDE`` 11.7, 3.2, 2.1
and 1.6 rad/s at 1 kHz, 200 Hz, 100 Hz, 50 Hz) the rate rule alone lets TDC diverge at 100 Hz;
with the TDE's bandwidth it stays stable at every one of these rates
(``tests/controllers/test_gains.py``). The sliding-mode laws keep the rate rule: their
switching term covers the TDE error (the hypothesis ``K >= |delta|`` of section 3), and slowing
them for the TDE's sake only made them track worse in the same runs.

The paper's bandwidth (about ``omega = 10 rad/s``) is kept while ``omega dt <= 0.1`` (100 Hz
and faster); below 100 Hz every time constant grows with ``dt`` so that ``omega dt`` stays 0.1:
at 50 Hz (``dt = 20 ms``) ``T_s = 2``, a bandwidth of 5 rad/s. At ``dt = 1 ms`` the gains are
the paper's, exactly (``T_s = 1``). The knee was measured: on the two-link arm and on one of
nearly constant inertia at 50 Hz, with ``M_bar`` from :func:`~tdcontrol.analysis.suggest_M_bar`,
``T_s = 1`` lets the switching terms of ANTSM chatter (``K_hat`` at ``K_max``, the torque at
its limit half of the time), ``T_s = 4`` tracks ten times worse than ``T_s = 2``, and
``T_s = 2`` keeps the torque off its limits for TDC and mostly for ANTSM.

Gains that are not rates (``M_bar``, ``tau_max``, ``accel_cutoff``, ...) pass through unchanged;
``L`` is a delay in seconds and is not a gain: it defaults to one sample of ``dt`` in every
controller. :func:`tdcontrol.controllers.gains_for_dt` gives the defaults of a law by its name.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .. import _validate as v

__all__ = ["PAPER_DT", "KNEE_DT", "PAPER_BANDWIDTH", "PAPER_DEFAULTS", "time_scale_for_dt",
           "scale_gains", "rescale_gains", "defaults_for_dt"]

#: The sample period the paper's gains are stated for [s].
PAPER_DT = 1e-3
#: Longest sample period [s] at which the paper's bandwidth is kept (see the module notes).
KNEE_DT = 1e-2

#: The paper's closed-loop bandwidth [rad/s]: the TDC baseline's double pole at -10 rad/s
#: (kp = 100, kd = 20), the time scale of every law's gains at 1 ms.
PAPER_BANDWIDTH = 10.0

#: Section 4.2 of the paper, and the TDC baseline's critically damped poles at -10 rad/s.
PAPER_DEFAULTS = {"k": 1.0, "a": 1.2, "rho1": 2.0, "rho2": 2.0, "beta": 0.5, "eta": 20.0,
                  "Delta": 0.002, "K_min": 2.0, "K_max": 10.0, "phi": 0.05,
                  "kp": 100.0, "kd": 20.0}

# How each gain scales: exponent of T_s and of eps (``k`` also depends on ``a``).
_TIME_POWER = {"rho1": -2, "rho2": -2, "K_min": -2, "K_max": -2, "K0": -2, "eta": -3,
               "kp": -2, "kd": -1, "phi": 0, "Delta": 0}
_ERROR_POWER = {"rho2": 1, "K_min": 1, "K_max": 1, "K0": 1, "eta": 1, "phi": 1, "Delta": 1}


def time_scale_for_dt(dt: float, tde_bandwidth: float | None = None) -> float:
    """``T_s(dt) = max(1, dt / KNEE_DT)``: the time scale of the default gains at ``dt`` [s];
    with ``tde_bandwidth`` [rad/s] (the TDE loop's, see the module notes) also at least
    ``PAPER_BANDWIDTH / tde_bandwidth``."""
    own = "time_scale_for_dt"
    dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
    ts = max(1.0, dt / KNEE_DT)
    if tde_bandwidth is None:
        return ts
    if tde_bandwidth == math.inf:  # an exact TDE (every mu = 1 with a measured velocity)
        return ts
    bw = v.check_number(own, "tde_bandwidth", tde_bandwidth, lo=0.0, lo_open=True)
    return max(ts, PAPER_BANDWIDTH / bw)


def _out(value):
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.tolist()


def scale_gains(gains: Mapping, *, time_scale: float = 1.0, error_scale: float = 1.0) -> dict:
    """The gains that make the closed loop the same in ``t' = t / T_s``, ``e' = e / eps``.

    Args:
        gains: gains by their paper names (scalars or per-joint lists); names that are not
            rates or error levels (``a``, ``beta``, ``M_bar``, ``L``, ...) are copied unchanged.
            ``k`` needs ``a`` in ``gains`` when ``error_scale != 1`` or ``time_scale != 1``.
        time_scale: ``T_s`` > 0 (2: everything twice as slow).
        error_scale: ``eps`` > 0 (2: boundary layer, dead zone and robust terms twice as large).

    Returns:
        A new dict (per-joint values as lists, scalars as floats).
    """
    own = "scale_gains"
    ts = v.check_number(own, "time_scale", time_scale, lo=0.0, lo_open=True)
    eps = v.check_number(own, "error_scale", error_scale, lo=0.0, lo_open=True)
    out = dict(gains)
    if ts == 1.0 and eps == 1.0:
        return out
    for name, value in gains.items():
        if name == "k":
            if "a" not in gains:
                raise v.ParameterError(f"{own}: scaling k needs the exponent a in gains",
                                       owner=own, name="gains", value=sorted(gains))
            a = np.asarray(gains["a"], dtype=float)
            out[name] = _out(np.asarray(value, dtype=float) * eps ** (1.0 - a) * ts**a)
        elif name in _TIME_POWER:
            factor = ts ** _TIME_POWER[name] * eps ** _ERROR_POWER.get(name, 0)
            out[name] = _out(np.asarray(value, dtype=float) * factor)
    return out


def rescale_gains(gains: Mapping, from_dt: float, to_dt: float) -> dict:
    """Move a gain set tuned at the sample period ``from_dt`` [s] to ``to_dt`` [s].

    :func:`scale_gains` with ``T_s = time_scale_for_dt(to_dt) / time_scale_for_dt(from_dt)``:
    the identity between periods at or below ``KNEE_DT``, and the composition of two moves is
    the direct move.
    """
    ts = time_scale_for_dt(to_dt) / time_scale_for_dt(from_dt)
    return scale_gains(gains, time_scale=ts)


def defaults_for_dt(names, dt: float, tde_bandwidth: float | None = None) -> dict:
    """The defaults of the gains ``names`` (those of :data:`PAPER_DEFAULTS`; the others are left
    out) at the sample period ``dt`` [s]: the paper's values moved by :func:`rescale_gains`,
    or with ``tde_bandwidth`` [rad/s] by ``time_scale_for_dt(dt, tde_bandwidth)``.
    :func:`tdcontrol.controllers.gains_for_dt` gives them for a law by its name."""
    paper = {k: PAPER_DEFAULTS[k] for k in names if k in PAPER_DEFAULTS}
    if tde_bandwidth is None:
        return rescale_gains(paper, PAPER_DT, dt)
    return scale_gains(paper, time_scale=time_scale_for_dt(dt, tde_bandwidth))
