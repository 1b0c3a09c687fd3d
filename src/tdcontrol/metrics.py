"""Tracking and effort metrics of a simulation result, per joint.

A *result* is any object with these attributes (a simulation result, or a
``types.SimpleNamespace`` built by hand):

* ``t``: sample times [s], shape (N+1,), strictly increasing;
* ``error``: tracking error ``e = q_d - q`` [rad], shape (N+1, n);
* ``tau``: applied torque [N m], shape (N+1, n);
* ``h``, ``h_hat``: true and time-delay-estimated lumped dynamics [N m], shape (N+1, n); all NaN
  for controllers without time delay estimation (TDE);
* ``K_hat``: adaptive switching gain, shape (N+1, n); all NaN for non-adaptive controllers.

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
]

@dataclass(frozen=True)
class Metric:
    """One metric of :func:`summary`: its name, its unit and how its joints merge into one value.

    Attributes:
        name: the key in :func:`summary` (and ``<name>_j<joint>`` in sweep rows).
        unit: SI unit of one value (``"rad"``, ``"N m"``...).
        combine: how the per-joint values merge into one number per run: ``"rms"`` (root mean
            square over joints: for an RMSE, the RMSE of every joint's error together),
            ``"max"``, ``"mean"`` or ``"sum"``.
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
)}
#: Units of the other per-joint quantities that documents carry beside the metrics.
_EXTRA_UNITS = {"windows": "rad", "saturation_fraction": "1"}
_COMBINE = {"rms": lambda x: np.sqrt(np.mean(x**2, axis=0)), "max": lambda x: np.max(x, axis=0),
            "mean": lambda x: np.mean(x, axis=0), "sum": lambda x: np.sum(x, axis=0)}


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
        ``K_hat_mean`` and ``K_hat_max``; for a result with end-effector series also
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
