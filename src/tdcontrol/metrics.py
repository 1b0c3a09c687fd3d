"""Tracking and effort metrics of a simulation result, per joint.

A *result* is any object with these attributes (a simulation result, or a
``types.SimpleNamespace`` built by hand):

* ``t``: sample times [s], shape (N+1,), strictly increasing;
* ``error``: tracking error ``e = q_d - q`` [rad], shape (N+1, n);
* ``tau``: applied torque [N m], shape (N+1, n);
* ``h``, ``h_hat``: true and time-delay-estimated lumped dynamics [N m], shape (N+1, n); all NaN
  for controllers without time delay estimation (TDE);
* ``K_hat``: adaptive switching gain, shape (N+1, n); all NaN for non-adaptive controllers;
* ``settings`` (optional): the run's record; ``settings["controller"]`` (its ``name``, ``M_bar``
  and gains) is what the Lyapunov metrics read (:func:`lyapunov_gain`); without it they are NaN.

A metric reads only the attributes it needs. Every metric returns a float array of shape (n,)
and takes an optional ``window=(t0, t1)`` [s] that keeps the samples with ``t0 <= t <= t1``;
the comparison has a slack of ``1e-9 * max(1, |t0|, |t1|)`` so that boundaries lying on the time
grid are included despite the rounding of ``k * dt``. Sums over the samples ``k`` below run over
the samples in the window.

The integral metrics use the rectangle rule over control samples: sample ``k`` stands for the
control period that follows it, ``dt_k = t[k+1] - t[k]`` (the last sample of the run reuses the
period before it), so on a uniform grid ``iae = dt * sum_k |e_k|``.

:func:`summary` gathers all metrics into the per-controller record of ``metrics.json``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import _validate as v
from .errors import ParameterTypeError, ShapeError

__all__ = [
    "Metric",
    "METRICS",
    "unit",
    "combine_joints",
    "rmse",
    "max_abs_error",
    "iae",
    "ise",
    "itae",
    "rms_torque",
    "torque_total_variation",
    "tde_error_rms",
    "K_hat_mean",
    "K_hat_max",
    "position_rmse",
    "orientation_rmse",
    "summary",
    "saturation_fraction",
    "LYAPUNOV_GAIN",
    "lyapunov_gain",
    "tde_delta",
    "tde_inverse",
    "lyapunov_share",
    "lyapunov_ratio_max",
]

@dataclass(frozen=True)
class Metric:
    """One metric of :func:`summary`: its name, its unit and how its joints merge into one value.

    Attributes:
        name: the key in :func:`summary` (and ``<name>_j<joint>`` in sweep rows).
        unit: SI unit of one value (``"rad"``, ``"N m"``...).
        combine: how the per-joint values merge into one number per run: ``"rms"`` (root mean
            square over joints: for an RMSE, the RMSE of every joint's error together),
            ``"max"``, ``"min"``, ``"mean"`` or ``"sum"``.
        description: a few words for tables and figure labels.
    """

    name: str
    unit: str
    combine: str
    description: str


#: The one table of metrics: every key of :func:`summary` (``windows`` holds RMSEs [rad]), in
#: its order; the simulation loop's accumulators, sweeps, tuning objectives, documents and the
#: report read names, units and joint merging from here.
METRICS = {m.name: m for m in (
    Metric("rmse", "rad", "rms", "RMS tracking error"),
    Metric("rmse_after_1s", "rad", "rms", "RMS tracking error over t >= 1 s"),
    Metric("max_abs_error", "rad", "max", "largest absolute tracking error"),
    Metric("iae", "rad s", "sum", "integral of the absolute error"),
    Metric("ise", "rad^2 s", "sum", "integral of the squared error"),
    Metric("itae", "rad s^2", "sum", "integral of time times the absolute error"),
    Metric("rms_torque", "N m", "sum", "RMS torque"),
    Metric("tau_total_variation", "N m", "sum", "total variation of the torque"),
    Metric("tde_error_rms", "N m", "sum", "RMS error of the time delay estimate"),
    Metric("K_hat_mean", "rad/s^2", "mean", "mean adaptive gain"),
    Metric("K_hat_max", "rad/s^2", "max", "largest adaptive gain"),
    Metric("lyapunov_share", "1", "min",
           "share of the samples where K_i >= |delta_i|, the hypothesis of the paper's "
           "Lyapunov argument (section 3), with delta = M_bar^-1 (h - h_hat) the TDE error of "
           "eq. (16) and K_i the switching gain the argument bounds it by: K_min (ANTSM), "
           "rho2 (NTSM, CNTSM); NaN for TDC and computed torque (no switching term)"),
    Metric("lyapunov_ratio_max", "1", "max",
           "largest |delta_i| / K_i over the run (> 1: the hypothesis of the Lyapunov "
           "argument fails somewhere; K_i as for lyapunov_share)"),
)}
#: Units of the other per-joint quantities that documents carry beside the metrics.
_EXTRA_UNITS = {"windows": "rad", "saturation_fraction": "1"}
_COMBINE = {"rms": lambda x: np.sqrt(np.mean(x**2, axis=0)), "max": lambda x: np.max(x, axis=0),
            "min": lambda x: np.min(x, axis=0), "mean": lambda x: np.mean(x, axis=0),
            "sum": lambda x: np.sum(x, axis=0)}


def unit(name: str) -> str:
    """The unit of metric ``name`` (also ``windows``, ``saturation_fraction``), or ``""``."""
    metric = METRICS.get(name)
    return metric.unit if metric is not None else _EXTRA_UNITS.get(name, "")


def combine_joints(name: str, values) -> np.ndarray:
    """Merge the per-joint values of metric ``name`` by its rule (:data:`METRICS`).

    Args:
        name: a key of :data:`METRICS`.
        values: shape (n_joints, ...): joints along the first axis.

    Returns:
        ``values`` reduced along the first axis; NaN where a joint is NaN.
    """
    metric = METRICS.get(name)
    if metric is None:
        _reject("combine_joints", "name", f"be one of {', '.join(METRICS)}", name)
    return _COMBINE[metric.combine](np.asarray(values, dtype=float))


#: Start [s] of the steady-state part of a run used by ``summary()["rmse_after_1s"]``.
_SETTLE_TIME = 1.0


_reject = v.reject  # the standard "<owner>.<name> must ..." message


def _times(owner: str, result) -> np.ndarray:
    if not hasattr(result, "t"):
        _reject(owner, "result", "have an attribute 't'", type(result).__name__,
                ParameterTypeError)
    t = v.check_array(owner, "result.t", result.t, (None,))
    if t.size == 0:
        _reject(owner, "result.t", "have at least 1 sample", t)
    if np.any(np.diff(t) <= 0.0):
        _reject(owner, "result.t", "be strictly increasing", t)
    return t


def _series(owner: str, result, name: str, size: int) -> np.ndarray:
    """Attribute ``name`` of ``result`` as a float array of shape (size, n); NaN allowed."""
    if not hasattr(result, name):
        _reject(owner, "result", f"have an attribute {name!r}", type(result).__name__,
                ParameterTypeError)
    return v.check_array(owner, f"result.{name}", getattr(result, name), (size, None),
                         finite=False)


def _mask(owner: str, t: np.ndarray, window, name: str = "window") -> np.ndarray:
    """Boolean mask of the samples of ``t`` within ``window`` (all of them when it is None)."""
    if window is None:
        return np.ones(t.size, dtype=bool)
    w = v.check_array(owner, name, window, (2,))
    t0, t1 = float(w[0]), float(w[1])
    if not t0 < t1:
        _reject(owner, name, "be (t0, t1) with t0 < t1", w)
    slack = 1e-9 * max(1.0, abs(t0), abs(t1))
    mask = (t >= t0 - slack) & (t <= t1 + slack)
    if not mask.any():
        _reject(owner, name,
                f"select at least one sample of the run (t from {t[0]:g} to {t[-1]:g} s)", w)
    return mask


def _periods(t: np.ndarray) -> np.ndarray:
    """``dt_k`` [s] of the rectangle rule: the control period that starts at each sample."""
    if t.size == 1:
        return np.zeros(1)
    dt = np.diff(t)
    return np.append(dt, dt[-1])


def _prepare(owner: str, result, window, *names: str):
    """Validated ``(t, mask, arrays...)`` for a metric reading the attributes ``names``."""
    t = _times(owner, result)
    arrays = [_series(owner, result, name, t.size) for name in names]
    widths = {a.shape[1] for a in arrays}
    if len(widths) > 1:
        shapes = ", ".join(f"{name} {a.shape}" for name, a in zip(names, arrays, strict=True))
        _reject(owner, "result", "have the same number of joints (columns) in every array",
                shapes, ShapeError)
    return (t, _mask(owner, t, window), *arrays)


def _windowed(owner: str, kernel, result, window, *names: str) -> np.ndarray:
    """``kernel(*arrays)`` of the attributes ``names`` of ``result``, validated and restricted
    to the samples of ``window``: a per-joint metric in the unit ``kernel`` gives it."""
    _, mask, *arrays = _prepare(owner, result, window, *names)
    return kernel(*(a[mask] for a in arrays))


def _error_integral(owner: str, integrand, result, window) -> np.ndarray:
    """Rectangle-rule integral over the window of ``integrand(t, e)`` per joint, from the
    sample times ``t`` [s] (a column, shape (K, 1)) and tracking errors ``e`` [rad], shape
    (K, n), of the window's samples; [unit of the integrand times s]."""
    t, mask, e = _prepare(owner, result, window, "error")
    return _weighted_sum(integrand(t[mask, None], e[mask]), _periods(t)[mask])


# The _-prefixed kernels take validated arrays already restricted to the window, so that
# summary() validates each attribute once and evaluates many windows.

def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x**2, axis=0))


def _max_abs(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x), axis=0)


def _weighted_sum(x: np.ndarray, dt: np.ndarray) -> np.ndarray:
    return np.sum(x * dt[:, None], axis=0)


def _total_variation(tau: np.ndarray, mask: np.ndarray) -> np.ndarray:
    # Only steps between two samples that are both in the window count.
    pairs = mask[1:] & mask[:-1]
    return np.sum(np.abs(np.diff(tau, axis=0))[pairs], axis=0)


def _nan_rms(x: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    count = ok.sum(axis=0)
    total = np.where(ok, x, 0.0) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt(total.sum(axis=0) / count), np.nan)


def _nan_mean(x: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    count = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.where(ok, x, 0.0).sum(axis=0) / count, np.nan)


def _nan_max(x: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    peak = np.where(ok, x, -np.inf).max(axis=0, initial=-np.inf)
    return np.where(ok.any(axis=0), peak, np.nan)


def rmse(result, window=None) -> np.ndarray:
    """Root mean square tracking error per joint [rad].

    .. math::

        \\mathrm{RMSE}_j = \\sqrt{\\frac{1}{|K|} \\sum_{k \\in K} e_{kj}^2}

    over the set ``K`` of samples in the window (an unweighted mean over samples, which is the
    time average on a uniform grid).

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,) [rad].

    Raises:
        ParameterError: the window is not ``t0 < t1`` or selects no sample of the run.
    """
    return _windowed("rmse", _rms, result, window, "error")


def max_abs_error(result, window=None) -> np.ndarray:
    """Largest absolute tracking error per joint [rad].

    .. math::

        \\max_{k \\in K} |e_{kj}|

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,) [rad].
    """
    return _windowed("max_abs_error", _max_abs, result, window, "error")


def iae(result, window=None) -> np.ndarray:
    """Integral of the absolute tracking error per joint [rad s].

    Rectangle rule over control samples, each sample weighted by the control period that
    follows it (the last sample of the run by the period before it):

    .. math::

        \\mathrm{IAE}_j = \\sum_{k \\in K} |e_{kj}|\\, \\Delta t_k, \\qquad
        \\Delta t_k = t_{k+1} - t_k.

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,) [rad s].
    """
    return _error_integral("iae", lambda t, e: np.abs(e), result, window)


def ise(result, window=None) -> np.ndarray:
    """Integral of the squared tracking error per joint [rad^2 s].

    Rectangle rule over control samples, as :func:`iae`:

    .. math::

        \\mathrm{ISE}_j = \\sum_{k \\in K} e_{kj}^2\\, \\Delta t_k

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,) [rad^2 s].
    """
    return _error_integral("ise", lambda t, e: e**2, result, window)


def itae(result, window=None) -> np.ndarray:
    """Integral of the time-weighted absolute tracking error per joint [rad s^2].

    The weight is the time since the start of the run, t = 0, not since the window start, so
    the ITAE of adjacent windows adds up to the ITAE of their union (up to a shared boundary
    sample) and a late error weighs the same whatever window it is seen through. Rectangle rule
    over control samples, as :func:`iae`:

    .. math::

        \\mathrm{ITAE}_j = \\sum_{k \\in K} t_k\\, |e_{kj}|\\, \\Delta t_k

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,) [rad s^2].
    """
    return _error_integral("itae", lambda t, e: t * np.abs(e), result, window)


def rms_torque(result, window=None) -> np.ndarray:
    """Root mean square applied torque per joint [N m].

    .. math::

        \\sqrt{\\frac{1}{|K|} \\sum_{k \\in K} \\tau_{kj}^2}

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,) [N m].
    """
    return _windowed("rms_torque", _rms, result, window, "tau")


def torque_total_variation(result, window=None) -> np.ndarray:
    """Total variation of the torque per joint [N m], the chattering index.

    .. math::

        \\mathrm{TV}_j = \\sum_{k,\\, k+1 \\in K} |\\tau_{k+1,j} - \\tau_{kj}|

    Only steps between two samples that are both in the window count; a single-sample window
    gives 0. A smooth torque gives roughly the sum of its monotone swings, a chattering one
    grows with every switch.

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,) [N m].
    """
    _, mask, tau = _prepare("torque_total_variation", result, window, "tau")
    return _total_variation(tau, mask)


def tde_error_rms(result, window=None) -> np.ndarray:
    """Root mean square error of the time delay estimate per joint [N m].

    .. math::

        \\sqrt{\\frac{1}{|K'|} \\sum_{k \\in K'} (h_{kj} - \\hat h_{kj})^2}

    where ``K'`` is the samples of the window at which both ``h`` and ``h_hat`` are finite
    (``h_hat`` is NaN before the delay line has filled). NaN for a joint with no such sample,
    which is the case for controllers without TDE.

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,) [N m], NaN where undefined.
    """
    return _windowed("tde_error_rms", lambda h, h_hat: _nan_rms(h - h_hat), result, window,
                     "h", "h_hat")


def K_hat_mean(result, window=None) -> np.ndarray:
    """Mean adaptive gain per joint, over the samples of the window where it is not NaN.

    .. math::

        \\frac{1}{|K'|} \\sum_{k \\in K'} \\hat K_{kj}

    Args:
        result: a simulation result (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,), in the units of the gain; NaN for non-adaptive controllers.
    """
    return _windowed("K_hat_mean", _nan_mean, result, window, "K_hat")


def K_hat_max(result, window=None) -> np.ndarray:
    """Largest adaptive gain per joint, over the samples of the window where it is not NaN.

    .. math::

        \\max_{k \\in K'} \\hat K_{kj}

    Args:
        result, window: the run and the ``(t0, t1)`` window [s], as for :func:`K_hat_mean`.

    Returns:
        Shape (n,), in the units of the gain; NaN for non-adaptive controllers.
    """
    return _windowed("K_hat_max", _nan_max, result, window, "K_hat")


#: The gain of each law that the paper's Lyapunov argument (section 3) needs to dominate the
#: TDE error ``delta`` of eq. (16), by the law's name (``settings["controller"]["name"]``):
#: ``K_min`` for ANTSM (eq. (19) to (20): ``K_hat >= K_min >= |delta_i|``, whatever the
#: switching form); ``rho2``, the gain of the boundary-layer switching term, for NTSM, eq. (38)
#: (``rho2 sat(s / phi)``) and CNTSM, eq. (37) (``rho2 sat(sig(s)^beta / phi^beta)``, which is
#: ``rho2 sgn(s)`` outside the layer): the same argument with a constant gain. TDC, eq. (6), and
#: computed torque have no switching term, so no such hypothesis: their Lyapunov metrics are NaN,
#: as are those of any other law (task-space forms and user laws included).
LYAPUNOV_GAIN = {"antsm": "K_min", "ntsm": "rho2", "cntsm": "rho2"}


@njit(cache=True, inline="always")
def inverse2(m11, m12, m21, m22):
    """The inverse of the 2 x 2 matrix ``[[m11, m12], [m21, m22]]`` as ``(i11, i12, i21, i22)``:
    the cofactors over the determinant, the operations every caller (the serial loop, the
    lanes, :func:`summary`) does, so the same bits."""
    det = m11 * m22 - m12 * m21
    return m22 / det, -m12 / det, -m21 / det, m11 / det


@njit(cache=True)
def tde_inverse(M_bar):
    """``M_bar^-1`` as the Lyapunov metrics use it for a non-diagonal ``M_bar`` (shape (n, n),
    symmetric positive definite): :func:`inverse2` for two joints, else Gauss-Jordan with
    partial pivoting. Compiled, and called by the simulation loops and by :func:`summary`
    alike, so that both get the same bits. (A diagonal ``M_bar`` is divided by, not inverted.)
    """
    n = M_bar.shape[0]
    out = np.empty((n, n))
    if n == 2:
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = inverse2(M_bar[0, 0], M_bar[0, 1],
                                                              M_bar[1, 0], M_bar[1, 1])
        return out
    a = M_bar.copy()
    for i in range(n):
        for j in range(n):
            out[i, j] = 1.0 if i == j else 0.0
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if p != c:
            for j in range(n):
                a[c, j], a[p, j] = a[p, j], a[c, j]
                out[c, j], out[p, j] = out[p, j], out[c, j]
        piv = a[c, c]
        for j in range(n):
            a[c, j] = a[c, j] / piv
            out[c, j] = out[c, j] / piv
        for r in range(n):
            f = a[r, c]
            if r != c and f != 0.0:
                for j in range(n):
                    a[r, j] = a[r, j] - f * a[c, j]
                    out[r, j] = out[r, j] - f * out[c, j]
    return out


def _settings_controller(result):
    settings = getattr(result, "settings", None)
    ctrl = settings.get("controller") if isinstance(settings, Mapping) else None
    return ctrl if isinstance(ctrl, Mapping) else None


def _settings_M_bar(owner: str, ctrl: Mapping, n: int) -> np.ndarray:
    """The run's ``M_bar`` as an (n, n) matrix, from its settings (a diagonal or a matrix)."""
    m = np.asarray(ctrl["M_bar"], dtype=float)
    if m.ndim <= 1:
        return np.diag(np.broadcast_to(m, (n,)))
    return v.check_array(owner, "result.settings['controller']['M_bar']", m, (n, n))


def lyapunov_gain(result) -> np.ndarray | None:
    """The gain ``K_i`` per joint that the paper's Lyapunov argument bounds ``|delta_i|`` by
    (:data:`LYAPUNOV_GAIN`: ``K_min`` for ANTSM, ``rho2`` for NTSM and CNTSM), read from
    ``result.settings["controller"]``; None for a law without one (TDC, computed torque, user
    and task-space laws) or a result without settings."""
    ctrl = _settings_controller(result)
    if ctrl is None or getattr(result, "x", None) is not None:
        return None
    key = LYAPUNOV_GAIN.get(ctrl.get("name"))
    if key is None or ctrl.get(key) is None or ctrl.get("M_bar") is None:
        return None
    return np.asarray(ctrl[key], dtype=float)


def _delta(dh: np.ndarray, M_bar: np.ndarray) -> np.ndarray:
    """``delta = M_bar^-1 dh`` per sample, ``dh = h - h_hat`` shape (K, n): a division by the
    diagonal when ``M_bar`` is diagonal, else the row sums of :func:`tde_inverse` in joint order
    (the simulation loop's operations, so its bits)."""
    n = M_bar.shape[0]
    if not np.any(M_bar[~np.eye(n, dtype=bool)]):
        return dh / np.diag(M_bar)
    inv = tde_inverse(np.ascontiguousarray(M_bar, dtype=float))
    out = np.empty_like(dh)
    for i in range(n):
        acc = np.zeros(dh.shape[0])
        for j in range(n):
            acc = acc + inv[i, j] * dh[:, j]
        out[:, i] = acc
    return out


def _lyapunov(delta: np.ndarray, gain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(share, ratio)`` per joint of the samples of ``delta`` (K, n) where it is finite: the
    share with ``|delta_i| <= gain_i`` and ``max |delta_i| / gain_i`` (infinite for a zero
    gain); NaN for a joint with no finite sample or no gain."""
    ad = np.abs(delta)
    use = np.isfinite(ad) & np.isfinite(gain)
    count = use.sum(axis=0)
    hold = (use & (ad <= gain)).sum(axis=0)
    peak = np.where(use, ad, 0.0).max(axis=0, initial=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(count > 0, hold / np.maximum(count, 1), np.nan)
        ratio = np.where(count > 0, np.where(gain > 0.0, peak / gain, np.inf), np.nan)
    return share, ratio


def tde_delta(result, window=None, M_bar=None) -> np.ndarray:
    """The TDE error of eq. (16), ``delta = -M_bar^-1 (h_hat - h)`` [rad/s^2], per sample and
    joint: the mismatch the switching term of the sliding-mode laws must dominate (eq. 15).

    Args:
        result: a run with ``t``, ``h`` and ``h_hat`` (see the module docstring).
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.
        M_bar: the constant TDE inertia [kg m^2] (n,) or (n, n); default the run's
            ``settings["controller"]["M_bar"]``.

    Returns:
        Shape (K, n) for the K samples of the window; NaN where ``h`` or ``h_hat`` is (with a
        non-diagonal ``M_bar`` a NaN of one joint reaches every joint).

    Raises:
        ParameterError: no ``M_bar`` given and none in the result's settings.
    """
    owner = "tde_delta"
    _, mask, h, h_hat = _prepare(owner, result, window, "h", "h_hat")
    n = h.shape[1]
    if M_bar is None:
        ctrl = _settings_controller(result)
        if ctrl is None or ctrl.get("M_bar") is None:
            _reject(owner, "M_bar", "be given for a result without "
                    "settings['controller']['M_bar']", None)
        M = _settings_M_bar(owner, ctrl, n)
    else:
        M = v.check_mass_matrix(owner, "M_bar", M_bar, n)
    return _delta((h - h_hat)[mask], np.asarray(M, dtype=float))


def _lyapunov_metrics(owner: str, result, window) -> tuple[np.ndarray, np.ndarray]:
    t, mask, h, h_hat = _prepare(owner, result, window, "h", "h_hat")
    n = h.shape[1]
    gain = lyapunov_gain(result)
    if gain is None:
        return np.full(n, np.nan), np.full(n, np.nan)
    gain = v.check_array(owner, "the Lyapunov gain of result.settings['controller']",
                         np.broadcast_to(gain, (n,)), (n,), finite=False)
    M = _settings_M_bar(owner, _settings_controller(result), n)
    return _lyapunov(_delta((h - h_hat)[mask], M), gain)


def lyapunov_share(result, window=None) -> np.ndarray:
    """Share of the samples at which the hypothesis of the paper's Lyapunov argument holds,
    per joint: ``K_i >= |delta_i(t)|`` (section 3, between eqs. (19) and (20)), with ``delta``
    the TDE error of eq. (16) (:func:`tde_delta`) and ``K_i`` the law's switching gain
    (:func:`lyapunov_gain`: ``K_min`` for ANTSM, ``rho2`` for NTSM and CNTSM).

    The paper assumes the hypothesis for all t and proves practical finite-time stability from
    it; a share below 1 says that the guarantee does not cover this run (the run may still
    track: the argument is sufficient, not necessary). Counted over the samples of the window
    where ``delta`` is finite.

    Args:
        result: a run with ``t``, ``h``, ``h_hat`` and ``settings["controller"]``.
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Returns:
        Shape (n,), in [0, 1]; NaN for a law without switching gain (TDC, computed torque) or a
        result without settings.
    """
    return _lyapunov_metrics("lyapunov_share", result, window)[0]


def lyapunov_ratio_max(result, window=None) -> np.ndarray:
    """Largest ``|delta_i(t)| / K_i`` per joint over the samples of the window where
    ``delta`` is finite: how far the TDE error of eq. (16) exceeds the gain the paper's
    Lyapunov argument needs to dominate it (at most 1 where the hypothesis holds throughout).
    ``K_i`` as for :func:`lyapunov_share`.

    Returns:
        Shape (n,); NaN where :func:`lyapunov_share` is; infinite for a zero gain.
    """
    return _lyapunov_metrics("lyapunov_ratio_max", result, window)[1]


def position_rmse(result, window=None) -> float:
    """RMSE of the end-effector position [mm] of a task-space run (or any result with
    end-effector series ``x``, ``x_d`` of shape (N+1, 3) [m]):

    .. math::

        1000 \\sqrt{\\frac{1}{|K|} \\sum_{k \\in K} \\lVert x_{d,k} - x_k \\rVert^2}

    the Euclidean distance, not a per-axis value.

    Args:
        result: a result with ``t``, ``x`` and ``x_d``.
        window: ``(t0, t1)`` [s] to restrict the samples to, or None for the whole run.

    Raises:
        ParameterError: the result has no end-effector series (a joint-space run).
    """
    owner = "position_rmse"
    t = _times(owner, result)
    if getattr(result, "x", None) is None or getattr(result, "x_d", None) is None:
        _reject(owner, "result", "have end-effector series x and x_d (a task-space run, or "
                "dataclasses.replace(result, x=..., x_d=...))", type(result).__name__)
    x = v.check_array(owner, "result.x", result.x, (t.size, 3))
    x_d = v.check_array(owner, "result.x_d", result.x_d, (t.size, 3))
    d2 = np.sum((x_d - x) ** 2, axis=1)[_mask(owner, t, window)]
    return float(1000.0 * np.sqrt(np.mean(d2)))


def orientation_rmse(R_d, R) -> float:
    """RMSE of the orientation error angle [deg] between two series of rotation matrices,
    shape (N, 3, 3) each: the angle of ``R_d R^T`` (the norm of the rotation-vector error,
    :func:`tdcontrol.kinematics.rotation_error`) at every sample."""
    owner = "orientation_rmse"
    R_d = v.check_array(owner, "R_d", R_d, (None, 3, 3))
    R = v.check_array(owner, "R", R, (R_d.shape[0], 3, 3))
    rel = np.einsum("kij,klj->kil", R_d, R)
    cos = np.clip(0.5 * (np.trace(rel, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    return float(np.degrees(np.sqrt(np.mean(np.arccos(cos) ** 2))))


def _window_label(t0: float, t1: float) -> str:
    return f"{t0:g}-{t1:g}"


def _as_list(x: np.ndarray) -> list:
    """Python floats, with NaN and infinity as None (strict JSON has neither)."""
    return [float(val) if np.isfinite(val) else None for val in x]


def named_windows(owner: str, windows) -> dict:
    """``windows`` as ``{label: (t0, t1)}``; a sequence of pairs gets ``"t0-t1"`` labels."""
    if windows is None:
        return {}
    if isinstance(windows, Mapping):
        out = {}
        for key, pair in windows.items():
            if not isinstance(key, str):
                _reject(owner, "windows", "have string labels as keys", key, ParameterTypeError)
            out[key] = pair
        return out
    if isinstance(windows, str | bytes) or not hasattr(windows, "__iter__"):
        _reject(owner, "windows", "be a mapping label -> (t0, t1) or a list of (t0, t1) pairs",
                windows, ParameterTypeError)
    out = {}
    for i, pair in enumerate(windows):
        w = v.check_array(owner, f"windows[{i}]", pair, (2,))
        out[_window_label(float(w[0]), float(w[1]))] = pair
    return out


def summary(result, windows=None) -> dict:
    """All metrics of one run, as the per-controller record of ``metrics.json``.

    Args:
        result: a simulation result (see the module docstring); ``h``, ``h_hat`` and ``K_hat``
            are required (all NaN when they do not apply).
        windows: extra RMSE windows: a mapping ``label -> (t0, t1)`` [s], or a sequence of
            ``(t0, t1)`` pairs labelled ``f"{t0:g}-{t1:g}"`` (``(6.2, 9.2)`` -> ``"6.2-9.2"``),
            or None for none. A window that selects no sample raises, as in :func:`rmse`.

    Returns:
        A dict with the keys ``rmse``, ``rmse_after_1s`` (RMSE over t >= 1 s; all None if the
        run ends before 1 s), ``max_abs_error``, ``windows`` (``{label: RMSE per joint}``),
        ``iae``, ``ise``, ``itae``, ``rms_torque``, ``tau_total_variation``, ``tde_error_rms``,
        ``K_hat_mean``, ``K_hat_max``, ``lyapunov_share`` and ``lyapunov_ratio_max`` (the
        hypothesis of the paper's Lyapunov argument, :func:`lyapunov_share`; None without a
        switching gain or without ``result.settings``); for a result with end-effector series also
        ``position_rmse_mm`` and ``position_windows_mm`` (:func:`position_rmse`, [mm]). Each
        per-joint value is a list of Python floats, one per joint,
        with NaN (and infinity) written as None, so ``json.dumps(..., allow_nan=False)``
        accepts the dict.
    """
    owner = "summary"
    t, _, e, tau, h, h_hat = _prepare(owner, result, None, "error", "tau", "h", "h_hat")
    # A task-space run has one K_hat per task coordinate, not per joint.
    K = _series(owner, result, "K_hat", t.size)
    n = e.shape[1]
    dt = _periods(t)
    abs_e = np.abs(e)

    slack = 1e-9 * max(1.0, _SETTLE_TIME)
    if t[-1] >= _SETTLE_TIME - slack:
        after = _as_list(_rms(e[t >= _SETTLE_TIME - slack]))
    else:
        after = [None] * n

    by_window = {}
    for name, pair in named_windows(owner, windows).items():
        mask = _mask(owner, t, pair, f"windows[{name!r}]")
        by_window[name] = _as_list(_rms(e[mask]))

    out = {
        "rmse": _as_list(_rms(e)),
        "rmse_after_1s": after,
        "max_abs_error": _as_list(abs_e.max(axis=0)),
        "windows": by_window,
        "iae": _as_list(_weighted_sum(abs_e, dt)),
        "ise": _as_list(_weighted_sum(e**2, dt)),
        "itae": _as_list(_weighted_sum(t[:, None] * abs_e, dt)),
        "rms_torque": _as_list(_rms(tau)),
        "tau_total_variation": _as_list(_total_variation(tau, np.ones(t.size, dtype=bool))),
        "tde_error_rms": _as_list(_nan_rms(h - h_hat)),
        "K_hat_mean": _as_list(_nan_mean(K)),
        "K_hat_max": _as_list(_nan_max(K)),
    }
    share, ratio = _lyapunov_metrics(owner, result, None)
    out["lyapunov_share"] = _as_list(share)
    out["lyapunov_ratio_max"] = _as_list(ratio)
    if getattr(result, "x", None) is not None:
        out["position_rmse_mm"] = position_rmse(result)
        out["position_windows_mm"] = {name: position_rmse(result, pair)
                                      for name, pair in named_windows(owner, windows).items()}
    return out


def saturation_fraction(result, torque_limit=None) -> np.ndarray:
    """Share of the samples at which the torque sat at its limit, per joint.

    Args:
        result: a run (``tau`` is read).
        torque_limit: per-joint limit [N m], shape (n,) (default: a robot scenario's
            ``result.info.scenario["torque_limit"]``).

    Returns:
        Shape (n,), in [0, 1]; zeros for a joint without limit.
    """
    owner = "saturation_fraction"
    tau = np.asarray(result.tau, dtype=float)
    n = tau.shape[1]
    if torque_limit is None:
        info = getattr(result, "info", None)
        torque_limit = (getattr(info, "scenario", None) or {}).get("torque_limit")
    if torque_limit is None:
        return np.zeros(n)
    lim = v.check_per_joint(owner, "torque_limit", torque_limit, n, lo=0.0, lo_open=True)
    if tau.shape[0] == 0:
        return np.zeros(n)
    # The controller clips to exactly the limit; a relative tolerance absorbs rounding.
    return np.mean(np.abs(tau) >= lim * (1.0 - 1e-9), axis=0)
