"""Figures of studies: a metric against a parameter, heatmaps over two parameters, the steps
of the Remark 1 tuning procedure, Optuna's history and Pareto front."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from .. import _validate as v
from ..errors import ParameterError, ParameterTypeError
from ..metrics import METRICS
from ..metrics import unit as metric_unit
from .figures import _check_size, _new_figure

__all__ = ["metric_figure", "heatmap_figure", "tuning_step_figure", "optuna_history_figure",
           "pareto_figure"]

#: A positive axis spanning more than this ratio is drawn on a log scale.
_WIDE_RATIO = 20.0
#: Attributes :func:`tuning_step_figure` reads from a step of the Remark 1 procedure.
_STEP_FIELDS = ("step", "parameter", "controller", "rule", "values", "objective", "chatter",
                "scanned", "chosen", "chatter_reference")


# -- sweeps and tuning --------------------------------------------------------------------------

def _check_text(owner: str, name: str, value) -> str:
    if not isinstance(value, str):
        raise ParameterTypeError(f"{v.label(owner, name)} must be a string, got {v.fmt(value)}",
                                 owner=owner, name=name, value=value)
    return value


def _per_run(owner: str, name: str, value, n: int | None = None) -> np.ndarray:
    # NaN and inf are data here: they mark runs that did not finish.
    return v.check_array(owner, name, value, (n,), finite=False)


def _real(owner: str, name: str, value) -> float:
    # check_array hands back at least one dimension: take the single number out.
    return float(np.ravel(v.check_array(owner, name, value, (), finite=False))[0])


def _metric_label(metric: str) -> str:
    """``metric`` with its unit from the metric table; a per-joint column (``rmse_j1``) has its
    metric's unit."""
    base = metric if metric in METRICS else metric.rsplit("_j", 1)[0]
    unit = metric_unit(base)
    return f"{metric} [{unit}]" if unit else metric


def _wide(x: np.ndarray) -> bool:
    x = x[np.isfinite(x)]
    return bool(x.size and x.min() > 0 and x.max() / x.min() > _WIDE_RATIO)


def _bins(x: np.ndarray, max_bins: int = 12):
    """Categories of ``x``: its distinct values when few, else quantile bins.

    Returns:
        The lower edge per category, the category index per sample (out of range for NaN)
        and a tick label per category.
    """
    values = np.unique(x[np.isfinite(x)])
    if values.size <= max_bins:
        return values, np.searchsorted(values, x), [f"{val:.3g}" for val in values]
    edges = np.unique(np.quantile(x[np.isfinite(x)], np.linspace(0, 1, max_bins + 1)))
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    labels = [f"{edges[i]:.3g}-{edges[i + 1]:.3g}" for i in range(edges.size - 1)]
    return edges[:-1], idx, labels


def metric_figure(x, y, param: str, metric: str, *, title: str = "", dpi: int = 110,
                  width: float = 6.0, height: float = 4.0) -> Figure:
    """A metric against one swept parameter: every run as a dot, the median per value as a line.

    The median line is drawn when the parameter takes at most 50 distinct values; runs that did
    not finish (metric NaN) are marked with a cross at the top of the finite values. An axis
    whose positive values span more than a factor of 20 is drawn on a log scale.

    Args:
        x: the parameter's value per run. Shape (N,).
        y: the metric per run, NaN where the run did not finish. Shape (N,).
        param: the parameter's name (the x label).
        metric: the metric's name (the y label, with its unit).
        title: the axes title; default ``"<metric> against <param>"``.
        dpi, width, height: resolution [dots per inch] and size [in].

    Returns:
        A :class:`matplotlib.figure.Figure` with one axes.

    Raises:
        ParameterTypeError: a non-numeric array or a non-string label.
        ShapeError: ``x`` and ``y`` differ in length or are not one-dimensional.
    """
    owner = "metric_figure"
    x = _per_run(owner, "x", x)
    y = _per_run(owner, "y", y, x.size)
    param, metric = _check_text(owner, "param", param), _check_text(owner, "metric", metric)
    title = _check_text(owner, "title", title)
    dpi, width, height = _check_size(owner, dpi, width, height)
    ok = np.isfinite(x) & np.isfinite(y)
    fig = _new_figure(width, height, dpi)
    ax = fig.add_subplot()
    ax.plot(x[ok], y[ok], "o", ms=3, alpha=0.35, color="#1f77b4", label="runs")
    values = np.unique(x[ok])
    if values.size <= 50:
        med = [np.median(y[ok][x[ok] == val]) for val in values]
        ax.plot(values, med, "-", color="#d62728", lw=1.5, label="median per value")
    bad = ~np.isfinite(y) & np.isfinite(x)
    if bad.any():
        ax.plot(x[bad], np.full(bad.sum(), np.nanmax(y) if ok.any() else 1.0), "x",
                color="black", label="not ok (diverged / invalid)")
    if _wide(x):
        ax.set_xscale("log")
    if _wide(y[ok]):
        ax.set_yscale("log")
    ax.set_xlabel(param)
    ax.set_ylabel(_metric_label(metric))
    ax.set_title(title or f"{metric} against {param}", fontsize=10, loc="left")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(fontsize=8)
    return fig


def heatmap_figure(x, y, values, x_param: str, y_param: str, metric: str, *, title: str = "",
                   dpi: int = 110, width: float | None = None,
                   height: float | None = None) -> Figure:
    """The mean of a metric over the runs of each cell of two parameters.

    A parameter's categories are its distinct values when it takes at most 12, else 12
    quantile bins. A cell's colour is the mean over its finished runs; a cell holding a run
    that did not finish is hatched. The colour scale is logarithmic when the positive cell
    means span more than a factor of 20.

    Args:
        x, y: the two parameters' values per run. Shape (N,) each.
        values: the metric per run, NaN where the run did not finish. Shape (N,).
        x_param, y_param: the parameters' names (axis labels).
        metric: the metric's name (colour bar label, with its unit).
        title: the axes title; default ``"mean <metric> over <x_param> and <y_param>"``.
        dpi: resolution [dots per inch].
        width, height: size [in]; default 1.2 in plus 0.55 in per column and 0.45 in per row
            (at least four of each).

    Returns:
        A :class:`matplotlib.figure.Figure`: the heatmap axes, then its colour bar.

    Raises:
        ParameterTypeError: a non-numeric array or a non-string label.
        ShapeError: the three arrays differ in length or are not one-dimensional.
    """
    owner = "heatmap_figure"
    px = _per_run(owner, "x", x)
    py = _per_run(owner, "y", y, px.size)
    z = _per_run(owner, "values", values, px.size)
    x_param, y_param = _check_text(owner, "x_param", x_param), _check_text(owner, "y_param",
                                                                           y_param)
    metric, title = _check_text(owner, "metric", metric), _check_text(owner, "title", title)
    dpi, width, height = _check_size(owner, dpi, width, height)
    _, ix, lx = _bins(px)
    _, iy, ly = _bins(py)
    grid = np.full((len(ly), len(lx)), np.nan)
    failed = np.zeros_like(grid, dtype=bool)
    for j in range(len(ly)):
        for i in range(len(lx)):
            cell = (ix == i) & (iy == j)
            if cell.any():
                vals = z[cell]
                failed[j, i] = not np.all(np.isfinite(vals))
                if np.isfinite(vals).any():
                    grid[j, i] = np.mean(vals[np.isfinite(vals)])
    fig = _new_figure(width or 1.2 + 0.55 * max(len(lx), 4),
                      height or 1.2 + 0.45 * max(len(ly), 4), dpi)
    ax = fig.add_subplot()
    finite = grid[np.isfinite(grid)]
    norm = LogNorm() if finite.size and finite.min() > 0 and _wide(finite) else None
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", norm=norm)
    for j, i in zip(*np.nonzero(failed), strict=True):
        ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, fill=False, hatch="xx", ec="white",
                               lw=0))
    ax.set_xticks(range(len(lx)), lx, rotation=45, ha="right", fontsize=7)
    ax.set_yticks(range(len(ly)), ly, fontsize=7)
    ax.set_xlabel(x_param)
    ax.set_ylabel(y_param)
    fig.colorbar(im, ax=ax, label=f"mean {_metric_label(metric)}")
    ax.set_title(title or f"mean {metric} over {x_param} and {y_param}", fontsize=10,
                 loc="left")
    return fig


def _step_fields(owner: str, step) -> dict:
    for attr in _STEP_FIELDS:
        if not hasattr(step, attr):
            raise ParameterTypeError(
                f"{owner}.step must be a tuning.StepSweep, got {type(step).__name__} without "
                f"{attr!r}", owner=owner, name="step", value=step)
    x = _per_run(owner, "step.values", step.values)
    if x.size == 0:
        raise ParameterError(f"{owner}.step.values must hold at least one value, got none",
                             owner=owner, name="step", value=step)
    return {"x": x, "obj": _per_run(owner, "step.objective", step.objective, x.size),
            "tv": _per_run(owner, "step.chatter", step.chatter, x.size),
            "scanned": v.check_int(owner, "step.scanned", step.scanned, lo=0),
            "chosen": v.check_number(owner, "step.chosen", step.chosen),
            "reference": _real(owner, "step.chatter_reference", step.chatter_reference),
            "number": v.check_int(owner, "step.step", step.step),
            "parameter": _check_text(owner, "step.parameter", step.parameter),
            "controller": _check_text(owner, "step.controller", step.controller),
            "rule": _check_text(owner, "step.rule", step.rule)}


def tuning_step_figure(step, objective: str, *, degrade: float, chatter: float,
                       dpi: int = 110, width: float = 6.4, height: float = 4.2) -> Figure:
    """One sweep of the Remark 1 tuning procedure: the objective and the chattering measure
    against the swept parameter, with the value the rule chose.

    Left axis: the objective per value (values the rule did not look at faded), and for the
    ``"best"`` and ``"lowest"`` rules the level ``(1 + degrade)`` times the best objective
    scanned. Right axis: the torque total variation [N m] per value and the chattering
    ceiling ``chatter`` times the reference. A value whose run did not finish is marked by a
    thin vertical line.

    Args:
        step: a :class:`tdcontrol.studies.tuning.StepSweep` (any object with its attributes
            ``step``,
            ``parameter``, ``controller``, ``rule``, ``values``, ``objective``, ``chatter``,
            ``scanned``, ``chosen``, ``chatter_reference``).
        objective: the objective's name (the left y label, with its unit).
        degrade: the relative degradation the rules tolerate, as a fraction.
        chatter: the chattering ceiling, as a multiple of the reference total variation.
        dpi, width, height: resolution [dots per inch] and size [in].

    Returns:
        A :class:`matplotlib.figure.Figure`: the objective axes, then its twin (the total
        variation).

    Raises:
        ParameterTypeError: ``step`` lacks an attribute, or a bad label.
        ParameterError: an empty grid, or a bad ``degrade`` / ``chatter``.
        ShapeError: the objective or chatter values do not match the grid.
    """
    owner = "tuning_step_figure"
    f = _step_fields(owner, step)
    objective = _check_text(owner, "objective", objective)
    degrade = v.check_number(owner, "degrade", degrade, lo=0.0)
    chatter = v.check_number(owner, "chatter", chatter, lo=0.0, lo_open=True)
    dpi, width, height = _check_size(owner, dpi, width, height)
    x, obj, tv = f["x"], f["obj"], f["tv"]
    fig = _new_figure(width, height, dpi)
    ax = fig.add_subplot()
    scanned = np.arange(x.size) < f["scanned"]
    ok = np.isfinite(obj)
    ax.plot(x[ok & scanned], obj[ok & scanned], "o-", color="#1f77b4", label=objective)
    if (ok & ~scanned).any():
        ax.plot(x[ok & ~scanned], obj[ok & ~scanned], "o", color="#1f77b4", alpha=0.3,
                label=f"{objective}, beyond the scan")
    ax.axvline(f["chosen"], color="#d62728", lw=1.2, ls="--", label=f"chosen {f['chosen']:.4g}")
    if f["rule"] in ("best", "lowest") and ok.any():
        best = np.min(obj[ok & scanned]) if (ok & scanned).any() else np.min(obj[ok])
        ax.axhline((1 + degrade) * best, color="0.5", lw=0.8, ls=":",
                   label=f"degrades: +{100 * degrade:g} % over the best")
    ax.set_xlabel(f["parameter"])
    ax.set_ylabel(_metric_label(objective))
    if x.min() > 0 and x.max() / x.min() > _WIDE_RATIO:
        ax.set_xscale("log")
    if ok.any() and obj[ok].min() > 0:
        ax.set_yscale("log")
    ax2 = ax.twinx()
    okt = np.isfinite(tv)
    ax2.plot(x[okt], tv[okt], "s-", ms=3, lw=0.8, color="#2ca02c", alpha=0.8,
             label="torque total variation")
    if okt.any() and math.isfinite(f["reference"]):
        ax2.axhline(chatter * f["reference"], color="#2ca02c", lw=0.8, ls=":",
                    label=f"chatters: {chatter:g} x the reference")
    if okt.any() and tv[okt].min() > 0:
        ax2.set_yscale("log")
    ax2.set_ylabel("torque total variation [N m]")
    bad = ~ok
    if bad.any():
        for xb in x[bad]:
            ax.axvline(xb, color="black", lw=0.5, alpha=0.3)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="best")
    ax.set_title(f"Remark 1, step {f['number']}: {f['parameter']} ({f['controller']}, rule "
                 f"{f['rule']})" + (f"; {int(bad.sum())} diverged" if bad.any() else ""),
                 fontsize=9.5, loc="left")
    ax.grid(True, lw=0.4, alpha=0.5)
    return fig


def optuna_history_figure(numbers, J, *, start: float, best: float, best_number: int,
                          study_name: str, tv=None, max_tv: float | None = None,
                          start_label: str = "paper's parameters",
                          dpi: int = 110, width: float = 6.4, height: float = 4.0) -> Figure:
    """The robust objective of every trial of a single-objective Optuna study, the best so far
    as a staircase, and the level of the paper's parameters.

    With ``max_tv``, a trial whose mean torque total variation exceeds it is infeasible: drawn
    hollow and left out of the best so far. A trial that diverged on a draw (``J`` not finite)
    is marked with a cross at the top of the finite values.

    Args:
        numbers: the trial numbers. Shape (N,); any order.
        J: the robust objective per trial [rad]. Shape (N,).
        start: the objective of the first trial [rad] (a dashed level), named
            ``start_label`` (the paper's parameters, a controller's default gains or a robot
            scenario's: :func:`tdcontrol.studies.tuning.start_label`).
        best, best_number: the best objective [rad] and its trial, for the title.
        study_name: the study's name, for the title.
        tv: the mean torque total variation per trial [N m] (NaN when unknown). Shape (N,);
            needed with ``max_tv`` only.
        max_tv: the feasibility ceiling on ``tv`` [N m]; default none.
        dpi, width, height: resolution [dots per inch] and size [in].

    Returns:
        A :class:`matplotlib.figure.Figure` with one axes.

    Raises:
        ParameterTypeError: a non-numeric array or value, or a non-string name.
        ParameterError: ``max_tv`` without ``tv``.
        ShapeError: the arrays differ in length or are not one-dimensional.
    """
    owner = "optuna_history_figure"
    num = _per_run(owner, "numbers", numbers)
    J = _per_run(owner, "J", J, num.size)
    start, best = _real(owner, "start", start), _real(owner, "best", best)
    best_number = v.check_int(owner, "best_number", best_number)
    study_name = _check_text(owner, "study_name", study_name)
    if max_tv is not None:
        max_tv = v.check_number(owner, "max_tv", max_tv)
        if tv is None:
            raise ParameterError(f"{owner}.tv must be given with max_tv, got None",
                                 owner=owner, name="tv", value=tv)
    feasible = np.ones(num.size, dtype=bool)
    if tv is not None:
        tv = _per_run(owner, "tv", tv, num.size)
        if max_tv is not None:
            feasible = tv <= max_tv
    dpi, width, height = _check_size(owner, dpi, width, height)
    # The staircase of the best so far needs the trials in the order they ran.
    order = np.argsort(num, kind="stable")
    num, J, feasible = num[order], J[order], feasible[order]
    fig = _new_figure(width, height, dpi)
    ax = fig.add_subplot()
    ok = np.isfinite(J)
    ax.plot(num[ok & feasible], J[ok & feasible], "o", ms=3.5, alpha=0.6, color="#1f77b4",
            label="trial")
    if (ok & ~feasible).any():
        ax.plot(num[ok & ~feasible], J[ok & ~feasible], "o", ms=3.5, mfc="none",
                color="#1f77b4", alpha=0.6, label=f"torque TV above {max_tv:g} N m")
    running = np.minimum.accumulate(np.where(ok & feasible, J, np.inf))
    ax.step(num[np.isfinite(running)], running[np.isfinite(running)], where="post",
            color="#d62728", label="best so far")
    ax.axhline(start, color="0.4", ls="--", lw=0.9, label=f"{start_label} {start:.4g}")
    if (~ok).any():
        ax.plot(num[~ok], np.full((~ok).sum(), np.nanmax(J[ok]) if ok.any() else 1.0), "x",
                color="black", label="diverged on a draw")
    if ok.any() and J[ok].min() > 0:
        ax.set_yscale("log")
    _finish_study_axes(ax, "trial",
                       f"Optuna study {study_name}: best {best:.4g} (trial {best_number})")
    return fig


def pareto_figure(J, tv, on_front, *, start, study_name: str,
                  start_label: str = "paper's parameters", dpi: int = 110,
                  width: float = 6.4, height: float = 4.4) -> Figure:
    """The trials of a two-objective Optuna study in the plane (torque total variation,
    robust objective), the Pareto front joined by a line, and the paper's parameters.

    Trials with a non-finite objective are left out. Both axes are logarithmic when every
    drawn value is positive.

    Args:
        J: the robust objective per trial [rad]. Shape (N,).
        tv: the mean torque total variation per trial [N m]. Shape (N,).
        on_front: whether each trial is on the Pareto front. Shape (N,).
        start: ``(J, tv)`` of the first trial, named ``start_label`` (as
            :func:`optuna_history_figure`).
        study_name: the study's name, for the title.
        dpi, width, height: resolution [dots per inch] and size [in].

    Returns:
        A :class:`matplotlib.figure.Figure` with one axes.

    Raises:
        ParameterTypeError: a non-numeric array or a non-string name.
        ShapeError: the arrays differ in length, or ``start`` is not a pair.
    """
    owner = "pareto_figure"
    J = _per_run(owner, "J", J)
    tv = _per_run(owner, "tv", tv, J.size)
    on = v.check_flags(owner, "on_front", on_front, (J.size,))
    start = v.check_array(owner, "start", start, (2,), finite=False)
    study_name = _check_text(owner, "study_name", study_name)
    dpi, width, height = _check_size(owner, dpi, width, height)
    fig = _new_figure(width, height, dpi)
    ax = fig.add_subplot()
    ok = np.isfinite(J) & np.isfinite(tv)
    ax.plot(tv[ok & ~on], J[ok & ~on], "o", ms=3.5, alpha=0.4, color="#1f77b4", label="trial")
    front_J, front_tv = J[ok & on], tv[ok & on]
    order = np.argsort(front_tv)
    ax.plot(front_tv[order], front_J[order], "o-", ms=5, color="#d62728", label="Pareto front")
    ax.plot(float(start[1]), float(start[0]), "*", ms=12, color="black",
            label=start_label)
    if ok.any() and min(J[ok].min(), tv[ok].min()) > 0:
        ax.set_xscale("log")
        ax.set_yscale("log")
    _finish_study_axes(ax, "mean torque total variation [N m]",
                       f"Optuna study {study_name}: {front_J.size} trials on the Pareto front")
    return fig


def _finish_study_axes(ax, xlabel: str, title: str) -> None:
    """The x label, the y label (the robust objective J [rad]), the title, the grid and the
    legend of a figure of an Optuna study."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("robust objective J [rad]")
    ax.set_title(title, fontsize=9.5, loc="left")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(fontsize=8)


