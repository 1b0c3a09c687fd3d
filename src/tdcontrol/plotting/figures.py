"""Figures of simulation results: the nine-panel overview and the zoom on the tracking errors
of the paper's cases, and the n-joint figures of the robot scenarios (the figures of sweeps and
tuning are in :mod:`tdcontrol.plotting.studies`).

The studies compute what to draw and hand it to the functions here. Figures are built as
:class:`matplotlib.figure.Figure` objects with an Agg canvas, without :mod:`matplotlib.pyplot`:
nothing here touches pyplot's global figure registry, opens a window or needs a display, and
the caller decides what to do with the figure (``fig.savefig(...)``, or let Jupyter show it).

>>> from tdcontrol import paper, plotting
>>> results = {name: paper.run(1, name) for name in ("antsm", "cntsm", "ntsm", "tdc")}
>>> fig = plotting.case_figure(results, case=1)           # Figure 2 of the paper
>>> fig = plotting.zoom_figure(results, paper.WINDOWS[1])  # Figure 3
>>> plotting.save_figure(fig, "case1-zoom", formats=("png", "pdf"))

Units on the axes: time [s], angles and angle errors [deg], torques and ``h - h_hat`` [N m],
``K_hat`` [rad/s^2] (it multiplies ``M_bar`` like an acceleration, eq. 39).

Sweeps and tuning, from arrays with one entry per run (or per trial):

>>> fig = plotting.metric_figure(eta, rmse, "eta", "rmse")         # metric against a parameter
>>> fig = plotting.heatmap_figure(eta, K_max, rmse, "eta", "K_max", "rmse")
>>> fig = plotting.tuning_step_figure(result.steps[0], "rmse", degrade=0.1, chatter=2.0)
>>> fig = plotting.optuna_history_figure(numbers, J, start=J[0], best=J.min(),
...                                      best_number=int(J.argmin()), study_name="case1")
>>> fig = plotting.pareto_figure(J, tv, on_front, start=(J[0], tv[0]), study_name="case1")

Metric axes carry the metric's unit (``rmse`` [rad], ``rms_torque`` [N m], ...); per-joint
columns (``rmse_j1``) take the unit of their metric.

Drawing: every curve is thin and slightly transparent, and in each panel the curves are
stacked by their spread, the widest at the bottom, so that no controller hides another (the
proposed one is not always on top). Notes on what a panel leaves out sit in its title line,
right-aligned (a left title moves up above them), never over the curves or the tick labels;
numbers in notes and on axes share one plain format (``-1000`` next to ``980``, no exponents
mixed in). Panels and legend entries appear only for what the run has and the figure shows.

Two readability rules, both announced in the panel they apply to:

* rare huge values (the start-up transient of the time delay estimate, say): the y-range of a
  panel is the 0.1 %-99.9 % quantile range of the plotted samples, widened by 15 %, whenever the
  full range is more than four times as wide; the panel says which peaks are outside the view;
* noise-dominated signals (the torque and ``h - h_hat`` of an encoder-only robot under
  measurement noise, where every controller's trace fills the same band): the raw samples are
  replaced by their centred moving averages over ``smooth_window`` seconds, drawn as a band
  (in bins of at least ``smooth_window``, the averages' 10 %-90 % quantiles, light) under a
  line (their mean per bin), since an average of differentiated noise still fills a solid
  block as a line; the y-range is fitted to the bands so that the controllers can be told
  apart, and the panel says so and gives the range of the raw samples. A panel is
  noise-dominated when the ripple around the moving average exceeds half the spread of the
  moving average itself (robust scales: median absolute deviation and interquartile range;
  median over the controllers drawn) and either the raw samples span more than four times the
  range of the averages or some raw line would be a solid block (in the median of 300 time
  columns it spans 30 % of the panel's range); the run must last at least ten averaging
  windows.

Any number of joints: :func:`case_figure` and :func:`zoom_figure` keep the paper's layout (a
column per joint) for two joints and switch to a row per joint beyond
(:func:`joint_overview_figure` with its tracking column, :func:`joint_zoom_figure`). Joints
are labelled with their names: given as ``joint_names`` (names or a plant), else those a run
records (``settings["plant"]["joint_names"]``, or the ``joints=[...]`` of a MuJoCo plant's
repr in its settings), else ``joint 1``, ``joint 2``... Titles and notes wider than their panel
and y labels longer than it is high are broken onto more lines.
"""

from __future__ import annotations

import ast
import functools
import io
import math
import re
import textwrap
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cbook import is_math_text
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import ScalarFormatter

from .. import _atomic
from .. import _validate as v
from ..errors import ParameterError, ParameterTypeError
from .decimate import decimate
from .layout import LEGEND_TOP, fixed_layout

__all__ = [
    "STYLE",
    "FORMATS",
    "case_figure",
    "zoom_figure",
    "joint_overview_figure",
    "joint_zoom_figure",
    "result_figure",
    "save_figure",
    "png_bytes",
]

#: Colour, line style and legend label per controller name. Controllers not listed get the
#: next colour of matplotlib's default cycle and their own name as label.
STYLE = {
    "antsm": {"color": "#d62728", "label": "ANTSM (proposed, eq. 39)", "lw": 1.3, "z": 5},
    "cntsm": {"color": "#1f77b4", "label": "CNTSM (Controller 2, eq. 37)", "lw": 1.1, "z": 4},
    "ntsm": {"color": "#2ca02c", "label": "NTSM (Controller 3, eq. 38)", "lw": 1.1, "z": 3},
    "tdc": {"color": "#9467bd", "label": "TDC (classical, eq. 6)", "lw": 1.1, "z": 2},
    "computed-torque": {"color": "#7f7f7f", "label": "computed torque (model-based)",
                        "lw": 1.0, "z": 1},
    "antsm-joint": {"color": "#ff7f0e", "label": "ANTSM in joint space (through IK)",
                    "lw": 1.1, "z": 4},
}
_REFERENCE = {"color": "black", "ls": "--", "lw": 1.0, "label": "reference $q_d$"}
_EXTRA_COLOURS = ("#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
#: File formats :func:`save_figure` writes.
FORMATS = ("png", "pdf", "svg")
_CLIP_QUANTILE = 0.001
_CLIP_FACTOR = 4.0
_CLIP_MARGIN = 0.15
#: A panel counts as noise-dominated when the ripple around the moving average is larger than
#: this fraction of the moving average's own spread (median over the controllers drawn).
_NOISE_RATIO = 0.5
#: Units of the per-joint metrics of :func:`tdcontrol.metrics.summary`, for axis labels.
#: The two-joint paper figures' size [in]: the width, the overview's height, and the zoom's
#: height for a number of windows (:func:`zoom_height`).
PAPER_WIDTH = 11.0
PAPER_OVERVIEW_HEIGHT = 15.0


def zoom_height(windows: int) -> float:
    """The height [in] of the two-joint zoom figure with ``windows`` windows."""
    return 3.3 * windows + 0.8


def _panel_letters():
    """Panel labels a, b, ..., z, then aa, ab, ...: an arm with many joints has more than 26
    panels."""
    import itertools
    import string

    for size in itertools.count(1):
        for letters in itertools.product(string.ascii_lowercase, repeat=size):
            yield "".join(letters)


def _check_size(owner: str, dpi, width, height) -> tuple[int, float | None, float | None]:
    dpi = v.check_int(owner, "dpi", dpi, lo=1)
    if width is not None:
        width = v.check_number(owner, "width", width, lo=0.0, lo_open=True)
    if height is not None:
        height = v.check_number(owner, "height", height, lo=0.0, lo_open=True)
    return dpi, width, height


def _check_results(owner: str, results) -> dict:
    if not isinstance(results, Mapping) or not results:
        raise ParameterTypeError(
            f"{owner}.results must be a non-empty mapping name -> Result, got "
            f"{v.fmt(results) if not isinstance(results, Mapping) else 'an empty mapping'}",
            owner=owner, name="results", value=results)
    for name, res in results.items():
        for attr in ("t", "q", "q_d", "error", "tau", "h", "h_hat", "K_hat"):
            if not hasattr(res, attr):
                raise ParameterTypeError(
                    f"{owner}.results[{name!r}] must be a Result, got {type(res).__name__} "
                    f"without {attr!r}", owner=owner, name="results", value=res)
    return dict(results)


def _styles(names) -> dict:
    out, extra = {}, iter(_EXTRA_COLOURS * 4)
    for name in names:
        out[name] = STYLE.get(name) or {"color": next(extra), "label": name, "lw": 1.0, "z": 1}
    return out


#: Opacity of every controller's curve, so that overlapping curves show through.
_ALPHA = 0.8


def _drawing_order(results: dict, styles: dict) -> list:
    """The controllers in the order of :data:`STYLE` (legends list them in reverse)."""
    return sorted(results, key=lambda name: styles[name]["z"])


def _stacking(series) -> dict:
    """``name -> zorder`` for the curves ``[(name, y), ...]`` of one panel: the widest spread
    (interquartile range) lowest, so that a narrow curve is never buried under a wide one."""
    def spread(y):
        y = np.asarray(y, dtype=float)
        y = y[np.isfinite(y)]
        return float(np.subtract(*np.quantile(y, [0.75, 0.25]))) if y.size else 0.0

    ranked = sorted(series, key=lambda item: -spread(item[1]))
    return {name: 2.0 + 0.1 * k for k, (name, _) in enumerate(ranked)}


def _line(ax, t, y, style: dict, zorder: float, label: str | None = None):
    return ax.plot(t, y, color=style["color"], lw=min(style["lw"], 1.0), alpha=_ALPHA,
                   zorder=zorder, label=style["label"] if label is None else label)


def fmt_number(x: float) -> str:
    """The one format of numbers in notes: three significant digits, plain notation
    (``-1000``, ``980``, ``0.0123``), an exponent only below 0.001."""
    x = float(x)
    if x == 0.0 or not math.isfinite(x):
        return f"{x:g}"
    if abs(x) >= 100.0:
        return f"{x:.0f}"
    if abs(x) >= 1e-3:
        return f"{x:.3g}"
    return f"{x:.2e}"


def _note(ax, lines) -> None:
    """Write a panel's note right-aligned in its title line (above the plot area, so it never
    covers a curve or a tick label); a left title moves up a line to make room."""
    lines = [part for line in lines for part in line.split("\n")]
    if not lines:
        return
    text = "\n".join(lines)
    ax.set_title(text, loc="right", fontsize=7, color="0.25")
    left = ax.get_title(loc="left")
    if left:  # a line break per note line lifts the left title above the note
        ax.set_title(left.rstrip("\n") + "\n" * len(lines), loc="left", fontsize=9.5)


def _robust_limits(ax, arrays, unit: str, what: str = "peaks") -> str | None:
    """Limit the y-axis of ``ax`` to the bulk of ``arrays`` when rare values would squash it."""
    finite = [a[np.isfinite(a)] for a in arrays]
    finite = [a for a in finite if a.size]
    if not finite:
        return None
    data = np.concatenate(finite)
    lo_all, hi_all = float(data.min()), float(data.max())
    lo, hi = np.quantile(data, [_CLIP_QUANTILE, 1.0 - _CLIP_QUANTILE])
    view = _clipped_view(ax, lo, hi, lo_all, hi_all)
    if view is None:
        return None
    return f"{what} outside view: {view[2]} {unit}"


def _clipped_view(ax, lo, hi, lo_all: float, hi_all: float):
    """Limit the y-axis of ``ax`` to the quantile range ``[lo, hi]`` widened by 15 % when the
    full range ``[lo_all, hi_all]`` of the samples is more than four times as wide.

    Returns:
        None when the full range stays in view; else the view's limits ``lo, hi`` and what is
        outside it (``"max 1000, min -3"``, numbers by :func:`fmt_number`).
    """
    span = hi - lo
    if span <= 0.0 or (hi_all - lo_all) <= _CLIP_FACTOR * span:
        return None
    lo, hi = lo - _CLIP_MARGIN * span, hi + _CLIP_MARGIN * span
    ax.set_ylim(lo, hi)
    outside = []
    if hi_all > hi:
        outside.append(f"max {fmt_number(hi_all)}")
    if lo_all < lo:
        outside.append(f"min {fmt_number(lo_all)}")
    return lo, hi, ", ".join(outside)


def _finish_axis(ax, ylabel: str, title: str, xlabel: bool) -> None:
    ax.set_title(title, fontsize=9.5, loc="left")
    ax.set_ylabel(ylabel, fontsize=9)
    if xlabel:
        ax.set_xlabel("time $t$ [s]", fontsize=9)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.tick_params(labelsize=8)
    ax.margins(x=0)
    # Plain tick labels: no "1e3" offset or exponent above the axis, the format of the notes
    # (a log axis keeps its own formatter).
    if isinstance(ax.yaxis.get_major_formatter(), ScalarFormatter):
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)


def _new_figure(width: float, height: float, dpi: int,
                layout: str | None = "constrained") -> Figure:
    """An empty figure on an Agg canvas; ``layout=None`` for the figures that place their
    panels with :func:`~tdcontrol.plotting.layout.fixed_layout`."""
    fig = Figure(figsize=(width, height), dpi=dpi, layout=layout)
    FigureCanvasAgg(fig)
    return fig


#: The signal rows of :func:`case_figure`, top to bottom: kind, y label (``{j}`` the joint's
#: number) and panel title (``{joint}`` the joint's label)
_CASE_ROWS = (
    ("tracking", "$q_{j}$ [deg]", "{joint}: tracking"),
    ("tde", "$h_{j} - \\hat h_{j}$ [N m]", "{joint}: TDE error $h - \\hat h$"),
    ("error", "$e_{j}$ [deg]", "{joint}: tracking error $e = q_d - q$"),
    ("torque", "$\\tau_{j}$ [N m]", "{joint}: control torque $\\tau$"),
)


def _check_smooth(owner: str, smooth, smooth_window) -> float:
    """Check ``smooth`` (``"auto"``, True or False) and return ``smooth_window`` [s], > 0."""
    if smooth not in (True, False, "auto"):
        raise ParameterError(f"{owner}.smooth must be 'auto', True or False, got {v.fmt(smooth)}",
                             owner=owner, name="smooth", value=smooth)
    return v.check_number(owner, "smooth_window", smooth_window, lo=0.0, lo_open=True)


def case_figure(results: Mapping, case: int | None = None, *, title: str | None = None,
                smooth: bool | str = "auto", smooth_window: float = 0.1, joint_names=None,
                dpi: int = 110, width: float | None = None,
                height: float | None = None) -> Figure:
    """The nine-panel overview of one case, as Figures 2, 4 and 6 of the paper; for an arm
    with more than two joints, one row per joint instead.

    Panels (joint 1 left, joint 2 right): (a, b) tracking ``q`` with the reference ``q_d``
    [deg]; (c, d) TDE error ``h - h_hat`` [N m]; (e, f) tracking error ``e = q_d - q`` [deg];
    (g, h) torque ``tau`` [N m]; (i) the adaptive gain ``K_hat`` of both joints, for every
    controller that has one, with its bounds ``K_min``, ``K_max`` when the run's settings
    record them. Every controller is overlaid, one colour each; a legend heads the figure.

    With more than two joints (a run file of a MuJoCo arm, say) the panels are those of
    :func:`joint_overview_figure` with its tracking column: a row per joint (tracking, error,
    torque, TDE error and, for adaptive runs, the gain ``K_hat_j`` in a panel of its own),
    labelled with the joints' names, and the torque limit ``tau_max`` of the controllers'
    settings when they all record the same one.

    Args:
        results: controller name -> :class:`~tdcontrol.simulation.Result` (any object with the
            Result's arrays). Its first entry gives the reference.
        case: the paper's case number, used in the default title only.
        title: figure title; default ``"Case <case>"`` or none.
        smooth: ``"auto"`` (in noise-dominated panels, bands of moving averages instead of
            the raw samples, see the module docstring), True (in every ``h - h_hat`` and
            torque panel) or False (raw samples only).
        smooth_window: length of the centred moving average [s].
        joint_names: the joints' names in the panel titles, as for
            :func:`joint_overview_figure` (default: those the runs record, else ``joint 1``,
            ``joint 2``...).
        dpi, width, height: resolution [dots per inch] and size [in]; default 11 x 15 in
            (12 in high without an adaptive gain) for two joints, else those of
            :func:`joint_overview_figure`.

    Returns:
        A :class:`matplotlib.figure.Figure` (Agg canvas; nothing is shown).

    Raises:
        ParameterTypeError: ``results`` is not a non-empty mapping of results.
        ParameterError: the results do not all have the same number of joints, or a bad
            ``smooth`` / ``smooth_window`` / ``joint_names``.
    """
    owner = "case_figure"
    results = _check_results(owner, results)
    smooth_window = _check_smooth(owner, smooth, smooth_window)
    n = _common_joints(owner, results)
    dpi, width, height = _check_size(owner, dpi, width, height)
    if title is None and case is not None:
        title = f"Case {case}"
    labels = _joint_labels(owner, results, n, joint_names)
    if n > 2:  # a column per joint would not fit: a row per joint
        return joint_overview_figure(results, title=title, smooth=smooth,
                                     smooth_window=smooth_window, tracking=True,
                                     joint_names=labels,
                                     torque_limit=_torque_limits(results, n), dpi=dpi,
                                     width=width, height=height)
    width = width or PAPER_WIDTH
    height = height or PAPER_OVERVIEW_HEIGHT
    styles = _styles(results)
    order = _drawing_order(results, styles)
    adaptive = any(np.isfinite(np.asarray(res.K_hat, dtype=float)).any()
                   for res in results.values())
    if not adaptive:  # no K_hat panel for runs without an adaptive gain
        height = height * 4.0 / 5.0
    fig = _new_figure(width, height, dpi, layout=None)
    grid = fig.add_gridspec(5 if adaptive else 4, n)
    letters = _panel_letters()
    # Twice the pixel width of the whole figure: at least two columns per pixel of a panel.
    axes = _case_signal_panels(fig, grid, letters, results, order, styles, labels,
                               2 * int(width * dpi), smooth, smooth_window)
    if adaptive:
        ax = fig.add_subplot(grid[4, :], sharex=axes[("tracking", 0)])
        _gain_panel(ax, results, order, styles, labels)
        joints = "joints 1 and 2" if n == 2 else "joint 1"
        _finish_axis(ax, "$\\hat K_j$ [rad/s$^2$]",
                     f"({next(letters)}) adaptive gain $\\hat K$, eq. (10), {joints}",
                     xlabel=True)
    for j in range(n):
        axes[("torque", j)].set_xlabel("time $t$ [s]", fontsize=9)
    _layout(fig, grid, _legend(fig, axes[("tracking", 0)], title))
    return fig


def _case_signal_panels(fig, grid, letters, results, order, styles, labels, columns: int,
                        smooth, smooth_window: float) -> dict:
    """The rows of :data:`_CASE_ROWS` of :func:`case_figure`, one column per joint (titled
    with its label of ``labels``), the
    reference ``q_d`` [deg] in the tracking panels, every panel sharing the time axis [s] of
    the first; each signal decimated to ``columns`` time columns.

    Returns:
        The axes by ``(kind, joint index)``.
    """
    first = next(iter(results.values()))
    axes = {}
    for r, (kind, ylabel, head) in enumerate(_CASE_ROWS):
        for j in range(len(labels)):
            ax = fig.add_subplot(grid[r, j], sharex=axes.get(("tracking", 0)))
            axes[(kind, j)] = ax
            if kind == "tracking":
                ax.plot(*decimate(first.t, np.rad2deg(first.q_d[:, j]), columns), **_REFERENCE,
                        zorder=10)
            note = _case_signals(ax, kind, j, results, order, styles, columns, smooth,
                                 smooth_window)
            _finish_axis(ax, ylabel.replace("{j}", str(j + 1)),
                         f"({next(letters)}) " + head.format(joint=labels[j]), xlabel=False)
            _note(ax, [note] if note else [])
    return axes


def _case_signals(ax, kind: str, j: int, results, order, styles, columns: int, smooth,
                  smooth_window: float) -> str | None:
    """Draw joint ``j``'s ``kind`` signal of every run in one panel of :func:`case_figure`:
    moving averages over ``smooth_window`` [s] where the panel is noise-dominated (``h - h_hat``
    and torque [N m]), else the raw samples, the y-range fitted to the bulk.

    Returns:
        The panel's note (what the view leaves out or smooths), or None.
    """
    series = [(name, _panel_series(kind, results[name], j)) for name in order]
    series = [(name, y) for name, y in series if y is not None]
    smoothed = _smoothed_series(kind, results, series, smooth, smooth_window)
    note = None
    if smoothed:
        curves, width = _draw_envelopes(ax, results, smoothed, styles, smooth_window)
        note = _envelope_view(ax, [y for _, y in series], curves, smooth_window, width, "N m")
    else:
        # Drawn from min/max per column (several columns per pixel): the same picture from a
        # fraction of the points.
        _draw_stacked(ax, results, series, styles, columns)
        if kind in ("tde", "error", "torque"):
            unit = "deg" if kind == "error" else "N m"
            note = _robust_limits(ax, [y for _, y in series], unit)
    if kind == "tde" and not series:
        _empty_note(ax, "no time delay estimate for these controllers")
    return note


def _smoothed_series(kind: str, results, series, smooth, smooth_window: float) -> dict:
    """The centred moving averages over ``smooth_window`` [s] of the curves ``series``
    (``[(name, y), ...]``) of a ``h - h_hat`` or torque panel, by name: all of them with
    ``smooth=True``; with ``"auto"`` only when the panel is noise-dominated and the run lasts
    ten windows or more; none (an empty dict) otherwise."""
    if kind not in ("tde", "torque") or smooth is False:
        return {}
    smoothed = {name: _moving_average(results[name].t, y, smooth_window) for name, y in series}
    span = max(float(results[name].t[-1] - results[name].t[0])
               for name, _ in series) if series else 0.0
    # An average needs many windows to show a trend; a short run is drawn raw.
    if smooth == "auto" and (span < 10.0 * smooth_window
                             or not _noise_dominated(series, smoothed)):
        return {}
    return smoothed


def _draw_stacked(ax, results, drawn, styles, columns: int) -> list:
    """Draw the curves ``drawn`` (``[(name, y), ...]``, on each run's time [s]) decimated to
    ``columns`` time columns, the widest spread lowest (:func:`_stacking`).

    Returns:
        The curves ``[(t, y), ...]``, every sample.
    """
    stack = _stacking(drawn)
    curves = []
    for name, y in drawn:
        _line(ax, *decimate(results[name].t, y, columns), styles[name], stack[name])
        curves.append((results[name].t, y))
    return curves


def _moving_average(t, y, window: float) -> np.ndarray:
    """Centred moving average of ``y`` over ``window`` seconds (fewer samples at the ends)."""
    t = np.asarray(t)
    if t.size < 2:
        return np.asarray(y, dtype=float)
    m = max(1, int(round(window / float(np.median(np.diff(t))))))
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y)
    c = np.concatenate([[0.0], np.cumsum(np.where(ok, y, 0.0))])
    k = np.concatenate([[0], np.cumsum(ok)])
    idx = np.arange(y.size)
    lo = np.clip(idx - m // 2, 0, y.size)
    hi = np.clip(idx + m - m // 2, 0, y.size)
    count = k[hi] - k[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (c[hi] - c[lo]) / count, np.nan)


#: The quantiles [-] between which a noise-dominated panel's band spans the moving average
#: in each bin.
_BAND = (0.1, 0.9)
#: Opacity of a band: four overlapping bands still let the lines and the grid through.
_BAND_ALPHA = 0.16
#: At most this many bins per noise-dominated panel (a bin is never shorter than the moving
#: average's window).
_BINS = 200


def _envelope(t, avg, window: float):
    """The moving average ``avg`` of a noise-dominated signal, sampled at the times ``t``
    [s], as a band: in consecutive bins of ``max(window, span / _BINS)`` seconds, its mean and
    its 10 % and 90 % quantiles.

    A moving average of noise that was differentiated (``h - h_hat`` and the torque of a run
    with noise on the measured angle) still swings over most of its range within a few
    samples, so that its line fills a solid block; the band shows that range and the mean the
    trend. The curves run from the first to the last time: the first and the last bin's values
    are repeated there.

    Returns:
        ``(x, mean, lo, hi, width)``: the times [s] of the curves, the three curves and the
        bin width [s].
    """
    t = np.asarray(t, dtype=float)
    avg = np.asarray(avg, dtype=float)
    if t.size < 2:
        return t, avg, avg, avg, 0.0
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(max(window, float(t[-1] - t[0]) / _BINS) / dt)))
    bins = -(-t.size // k)
    pad = np.full(bins * k - t.size, np.nan)
    blocks = np.concatenate([avg, pad]).reshape(bins, k)
    times = np.concatenate([t, pad]).reshape(bins, k)
    with warnings.catch_warnings():  # a bin of NaN only (a diverged run) stays NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(blocks, axis=1)
        lo, hi = np.nanquantile(blocks, _BAND, axis=1)
        mid = 0.5 * (times[:, 0] + np.nanmax(times, axis=1))

    head, tail = int(mid[0] > t[0]), int(mid[-1] < t[-1])

    def ends(y):
        return np.concatenate([y[:head], y, y[len(y) - tail:]])

    x = np.concatenate([t[:head], mid, t[t.size - tail:]])
    return x, ends(mean), ends(lo), ends(hi), k * dt


def _draw_envelopes(ax, results, smoothed: dict, styles, window: float) -> tuple[list, float]:
    """Draw each run's moving average of ``smoothed`` (name -> average over ``window`` [s])
    as its :func:`_envelope`: a light band in the run's colour and the bin means as its line,
    every band under every line, the widest line lowest.

    Returns:
        The band edges ``[(x, lo), (x, hi), ...]`` (for fitting the view) and the bin width
        [s].
    """
    stack = _stacking(list(smoothed.items()))
    curves, width = [], 0.0
    for k, (name, avg) in enumerate(smoothed.items()):
        x, mean, lo, hi, width = _envelope(results[name].t, avg, window)
        style = styles[name]
        ax.fill_between(x, lo, hi, color=style["color"], alpha=_BAND_ALPHA, lw=0.0,
                        zorder=1.0 + 0.01 * k, label="_band")
        _line(ax, x, mean, style, stack[name])
        curves += [(x, lo), (x, hi)]
    return curves, width


def _band_words(window: float, width: float, short: bool = False) -> str:
    """How a noise-dominated panel draws its curves, for its note (``short``: for the narrow
    panels of the n-joint figures; the bin width only when it is not the window's)."""
    band = f"{_BAND[0] * 100:g}-{_BAND[1] * 100:g} % band"
    if short:
        per = "" if math.isclose(width, window, rel_tol=0.01) else f" per {fmt_number(width)} s"
        return f"{window * 1e3:g} ms averages: mean, {band}{per}"
    return f"{window * 1e3:g} ms moving averages: mean (line) and {band} per {fmt_number(width)} s"


def _envelope_view(ax, raw, curves, window: float, width: float, unit: str) -> str | None:
    """Fit the y-range to the bands ``curves`` (``[(x, edge), ...]``) and state how the panel
    draws and what the raw samples ``raw`` do."""
    edges = [np.asarray(y, dtype=float) for _, y in curves]
    edges = np.concatenate([y[np.isfinite(y)] for y in edges]) if edges else np.empty(0)
    data = np.concatenate([a[np.isfinite(a)] for a in raw]) if raw else np.empty(0)
    if edges.size == 0 or data.size == 0:
        return None
    lo, hi = float(edges.min()), float(edges.max())
    span = hi - lo
    if not span > 1e-9 * max(1.0, abs(lo), abs(hi)):
        span = 0.1 * max(1.0, abs(lo), abs(hi))  # a flat average: show a band around it
    ax.set_ylim(lo - 0.08 * span, hi + 0.08 * span)
    return (f"{_band_words(window, width)}\nraw samples (noise-dominated, not drawn) span "
            f"{fmt_number(data.min())} to {fmt_number(data.max())} {unit}")


def _noise_dominated(series, smoothed) -> bool:
    ratios = []
    for name, y in series:
        avg = smoothed[name]
        ok = np.isfinite(y) & np.isfinite(avg)
        if ok.sum() < 3:
            continue
        # Robust scales (median absolute deviation, interquartile range), so that a rare
        # spike does not make a smooth signal look noisy.
        ripple = 1.4826 * np.median(np.abs(y[ok] - avg[ok]))
        q25, q75 = np.quantile(avg[ok], [0.25, 0.75])
        spread = (q75 - q25) / 1.349
        ratios.append(np.inf if spread == 0.0 else ripple / spread)
    if not ratios or float(np.median(ratios)) <= _NOISE_RATIO:
        return False
    # Smooth only when the raw samples would squash the averages into a thin band, or when
    # some run's raw line would fill the panel as a solid block.
    raw = np.concatenate([y[np.isfinite(y)] for _, y in series])
    avg = np.concatenate([a[np.isfinite(a)] for a in smoothed.values()])
    return (float(np.ptp(raw)) > _CLIP_FACTOR * float(np.ptp(avg))
            or _solid_block([y for _, y in series]))


#: A raw line fills its panel as a solid block when, in the median one of ``_BLOCK_COLUMNS``
#: time columns, it spans more than this fraction of the panel's range.
_BLOCK_SHARE = 0.3
_BLOCK_COLUMNS = 300


def _solid_block(ys) -> bool:
    """Whether some curve of ``ys`` (raw samples on a uniform time grid) would be drawn as a
    solid block: its median range within one of ``_BLOCK_COLUMNS`` time columns is more than
    ``_BLOCK_SHARE`` of the 0.1 %-99.9 % quantile range of all the curves."""
    finite = [np.asarray(y, dtype=float) for y in ys]
    data = np.concatenate([y[np.isfinite(y)] for y in finite]) if finite else np.empty(0)
    if data.size == 0:
        return False
    lo, hi = np.quantile(data, [_CLIP_QUANTILE, 1.0 - _CLIP_QUANTILE])
    if not hi > lo:
        return False
    for y in finite:
        k = y.size // _BLOCK_COLUMNS
        if k < 2:
            continue
        blocks = y[:k * _BLOCK_COLUMNS].reshape(_BLOCK_COLUMNS, k)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ranges = np.nanmax(blocks, axis=1) - np.nanmin(blocks, axis=1)
        ranges = ranges[np.isfinite(ranges)]
        if ranges.size and float(np.median(ranges)) > _BLOCK_SHARE * (hi - lo):
            return True
    return False


def _common_joints(owner: str, results: dict) -> int:
    joints = {np.shape(res.q)[1] for res in results.values()}
    if len(joints) != 1:
        raise ParameterError(f"{owner}.results must all have the same number of joints, got "
                             f"{sorted(joints)}", owner=owner, name="results")
    return joints.pop()


#: The joint names in a MuJoCo plant's repr, as :class:`~tdcontrol.simulation.Result`'s
#: ``settings["plant"]["repr"]`` records it (``joints=['shoulder', 'elbow'] (all)``).
_REPR_JOINTS = re.compile(r"joints=(\[[^\]]*\])")


def _names_of(names, n: int) -> tuple | None:
    """``names`` as a tuple of ``n`` non-empty strings, or None when it is not one."""
    if isinstance(names, str) or not isinstance(names, Sequence) or len(names) != n:
        return None
    if not all(isinstance(x, str) and x.strip() for x in names):
        return None
    return tuple(x.strip() for x in names)


def _recorded_joint_names(res, n: int) -> tuple | None:
    """The joint names a run carries: its plant's ``joint_names`` when it holds the plant,
    else its settings' ``plant.joint_names``, else those in its settings' plant repr (a
    :class:`~tdcontrol.plants.mujoco.MujocoPlant` lists them there); None without any."""
    plant = getattr(res, "plant", None)
    names = _names_of(getattr(res, "joint_names", None), n) or _names_of(
        getattr(plant, "joint_names", None), n)
    if names:
        return names
    settings = getattr(res, "settings", None)
    record = settings.get("plant") if isinstance(settings, Mapping) else None
    if not isinstance(record, Mapping):
        return None
    names = _names_of(record.get("joint_names"), n)
    if names:
        return names
    match = _REPR_JOINTS.search(str(record.get("repr", "")))
    if match is None:
        return None
    try:
        return _names_of(ast.literal_eval(match.group(1)), n)
    except (ValueError, SyntaxError):
        return None


def _joint_labels(owner: str, results: dict, n: int, joint_names) -> tuple:
    """The label of each joint in the figures: ``joint_names`` (``n`` names, or a plant with
    ``joint_names``) when given, else the names the first run that records them carries
    (:func:`_recorded_joint_names`), else ``"joint 1"``, ``"joint 2"``, ..."""
    if joint_names is not None:
        given = getattr(joint_names, "joint_names", joint_names)
        names = _names_of(given, n)
        if names is None:
            raise ParameterError(f"{owner}.joint_names must be {n} non-empty names (one per "
                                 f"joint) or a plant with joint_names, got {v.fmt(given)}",
                                 owner=owner, name="joint_names", value=joint_names)
        return names
    for res in results.values():
        names = _recorded_joint_names(res, n)
        if names:
            return names
    return tuple(f"joint {j + 1}" for j in range(n))


def _torque_limits(results: dict, n: int):
    """The torque limit [N m] per joint that every run's controller settings record as
    ``tau_max`` (the same for all of them), or None."""
    limits = set()
    for res in results.values():
        settings = getattr(res, "settings", None)
        ctrl = settings.get("controller") if isinstance(settings, Mapping) else None
        value = ctrl.get("tau_max") if isinstance(ctrl, Mapping) else None
        if value is None:
            return None
        try:
            arr = np.broadcast_to(np.asarray(value, dtype=float), (n,))
        except (TypeError, ValueError):
            return None
        limits.add(tuple(arr.tolist()))
    if len(limits) != 1:
        return None
    arr = np.array(limits.pop())
    return arr if bool(np.all(np.isfinite(arr) & (arr > 0.0))) else None


def _panel_series(kind: str, res, j: int):
    if kind == "tracking":
        return np.rad2deg(res.q[:, j])
    if kind == "error":
        return np.rad2deg(res.error[:, j])
    if kind == "torque":
        return np.asarray(res.tau[:, j])
    if kind == "tde":
        y = np.asarray(res.h[:, j]) - np.asarray(res.h_hat[:, j])
        return y if np.isfinite(y).any() else None
    raise AssertionError(kind)


def _empty_note(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=8,
            color="0.4")


def _gain_panel(ax, results, order, styles, labels) -> None:
    dashes = ("-", "--", ":", "-.")
    bounds = set()
    drawn = False
    for name in order:
        res = results[name]
        K = np.asarray(res.K_hat)
        if not np.isfinite(K).any():
            continue
        for j, joint in enumerate(labels):
            # Every sample: the dashes of a line follow its length, which decimating a noisy
            # signal shortens, so a decimated dashed line would look different.
            ax.plot(res.t, K[:, j], color=styles[name]["color"], ls=dashes[j % 4], lw=1.0,
                    alpha=_ALPHA, label=f"{styles[name]['label']}, {joint}")
        drawn = True
        ctrl = getattr(res, "settings", {}).get("controller", {})
        for key in ("K_min", "K_max"):
            vals = ctrl.get(key)
            if vals is not None:
                bounds.update(np.atleast_1d(np.asarray(vals, dtype=float)).tolist())
    for b in sorted(bounds):
        ax.axhline(b, color="0.45", lw=0.8, ls=(0, (4, 3)), zorder=0)
    if bounds:
        lo, hi = min(bounds), max(bounds)
        pad = 0.08 * max(hi - lo, 1.0)
        ax.set_ylim(lo - pad, hi + pad)
        ax.text(1.0, hi, " $K_{max}$", transform=ax.get_yaxis_transform(), va="center",
                fontsize=8, color="0.3", clip_on=False)
        ax.text(1.0, lo, " $K_{min}$", transform=ax.get_yaxis_transform(), va="center",
                fontsize=8, color="0.3", clip_on=False)
    if drawn:
        # Above the panel, on the line of its title, so that it never hides the curves.
        ax.legend(fontsize=8, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=4,
                  frameon=False, borderaxespad=0.2)
    else:
        _empty_note(ax, "no adaptive gain: none of these controllers adapts $\\hat K$")


def _legend(fig, ax, title: str | None):
    # Reference first, then the controllers with the proposed one first: the reverse of the
    # drawing order. The figure title heads the legend so that the two cannot overlap.
    handles, labels = ax.get_legend_handles_labels()
    pairs = list(zip(handles, labels, strict=True))
    ref = [p for p in pairs if p[1] == _REFERENCE["label"]]
    rest = [p for p in pairs if p[1] != _REFERENCE["label"]][::-1]
    return _figure_legend(fig, ref + rest, title)


def _figure_legend(fig, pairs, title: str | None, ncol: int = 5):
    """A legend of ``(handle, label)`` pairs above the panels, headed by the figure title;
    returned. On a figure without a layout engine it hangs ``LEGEND_TOP`` below the top edge
    (:func:`~tdcontrol.plotting.layout.fixed_layout` puts the panels below it)."""
    if title:
        # About 9 characters per inch at this size: wrap rather than clip a long title.
        width = max(40, int(fig.get_figwidth() * 8.5))
        title = "\n".join(textwrap.fill(line, width) for line in title.splitlines())
    if fig.get_layout_engine() is None:
        place = {"loc": "upper center",
                 "bbox_to_anchor": (0.5, 1.0 - LEGEND_TOP / fig.get_figheight()),
                 "borderaxespad": 0.0}
    else:
        place = {"loc": "outside upper center"}
    legend = fig.legend([p[0] for p in pairs], [p[1] for p in pairs], **place,
                        ncol=min(len(pairs), ncol), fontsize=9,
                        frameon=False, title=title, alignment="center",
                        title_fontproperties={"size": 12, "weight": "bold"})
    legend.get_title().set_multialignment("center")
    return legend


def _check_windows(owner: str, windows) -> list:
    if isinstance(windows, Mapping):
        items = list(windows.items())
    elif isinstance(windows, Sequence) and not isinstance(windows, str):
        items = [(None, w) for w in windows]
    else:
        raise ParameterTypeError(
            f"{owner}.windows must be a sequence of (t0, t1) pairs or a mapping label -> pair, "
            f"got {v.fmt(windows)}", owner=owner, name="windows", value=windows)
    if not items:
        raise ParameterError(f"{owner}.windows must hold at least one window, got none",
                             owner=owner, name="windows", value=windows)
    out = []
    for i, (label, w) in enumerate(items):
        arr = v.check_array(owner, f"windows[{i}]", w, (2,))
        if not arr[0] < arr[1]:
            raise ParameterError(f"{owner}.windows[{i}] must be (t0, t1) with t0 < t1, got "
                                 f"{v.fmt(arr)}", owner=owner, name="windows", value=w)
        out.append((label, float(arr[0]), float(arr[1])))
    return out


def zoom_figure(results: Mapping, windows, *, title: str | None = None,
                window_names: Sequence[str] | None = None, joint_names=None, dpi: int = 110,
                width: float | None = None, height: float | None = None) -> Figure:
    """The tracking errors in time windows, as Figures 3, 5 and 7 of the paper.

    One row per window, one column per joint; each panel shows ``e = q_d - q`` [deg] of every
    controller, the y-range fitted to the samples inside the window. An arm with more than
    two joints gets :func:`joint_zoom_figure` instead (a row per joint, a column per window).

    Args:
        results: controller name -> Result.
        windows: ``[(t0, t1), ...]`` [s] (for instance ``paper.WINDOWS[case]``) or a mapping
            label -> (t0, t1).
        title: figure title.
        window_names: a name per window for the panel titles (what the window holds:
            ``tdcontrol reproduce`` names the paper's windows ``"initial phase"``, ``"peak
            phase"`` and ``"steady phase"``, case 3's last one ``"corner at 13 s"``); default
            none.
        joint_names: the joints' names in the panel titles, as for
            :func:`joint_overview_figure`.
        dpi, width, height: resolution [dots per inch] and size [in]; default 11 in wide and
            3.3 in high per window (more than two joints: those of
            :func:`joint_zoom_figure`).

    Returns:
        A :class:`matplotlib.figure.Figure`.

    Raises:
        ParameterTypeError: bad ``results`` or ``windows``.
        ParameterError: a window with ``t0 >= t1`` or outside every run.
    """
    owner = "zoom_figure"
    results = _check_results(owner, results)
    wins = _check_windows(owner, windows)
    if window_names is not None and len(window_names) != len(wins):
        raise ParameterError(f"{owner}.window_names must have one name per window "
                             f"({len(wins)}), got {len(window_names)}", owner=owner,
                             name="window_names", value=window_names)
    n = _common_joints(owner, results)
    dpi, width, height = _check_size(owner, dpi, width, height)
    labels = _joint_labels(owner, results, n, joint_names)
    if n > 2:  # a column per joint would not fit: a row per joint, a column per window
        names = [window_names[r] if window_names is not None else label
                 for r, (label, _, _) in enumerate(wins)]
        spans = [(t0, t1) for _, t0, t1 in wins]
        if all(names) and len(set(names)) == len(names):
            spans = dict(zip(names, spans, strict=True))
        return joint_zoom_figure(results, spans, title=title, joint_names=labels, dpi=dpi,
                                 width=width, height=height)
    width = width or PAPER_WIDTH
    styles = _styles(results)
    order = _drawing_order(results, styles)
    fig = _new_figure(width, height or zoom_height(len(wins)), dpi, layout=None)
    columns = 2 * int(width * dpi)  # at least two columns per pixel of a panel
    grid = fig.add_gridspec(len(wins), n)
    letters = _panel_letters()
    first_ax = None
    for r, (label, t0, t1) in enumerate(wins):
        for j in range(n):
            ax = fig.add_subplot(grid[r, j])
            first_ax = first_ax or ax
            _window_errors(ax, results, order, styles, j, t0, t1, owner, r, columns)
            ax.set_xlim(t0, t1)
            ax.axhline(0.0, color="0.5", lw=0.6, zorder=0)
            phase = window_names[r] if window_names is not None else label
            head = f"({next(letters)}) {labels[j]}: error, $t \\in [{t0:g}, {t1:g}]$ s"
            if phase:
                head += f" ({phase})"
            _finish_axis(ax, f"$e_{j + 1}$ [deg]", head, xlabel=r == len(wins) - 1)
    _layout(fig, grid, _legend(fig, first_ax, title))
    return fig


# -- n-joint figures (robot arms) -------------------------------------------------------------

_EVENT = {"color": "0.2", "ls": (0, (1, 2)), "lw": 1.0, "zorder": 0.5}
_LIMIT = {"color": "#b22222", "ls": (0, (6, 3)), "lw": 0.9, "zorder": 0.6}
_BOUND = {"color": "0.45", "ls": (0, (4, 3)), "lw": 0.8, "zorder": 0.4}
_NOTE = {"fontsize": 7, "color": "0.2", "zorder": 30, "in_layout": False,
         "bbox": {"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.7", "alpha": 0.85}}
#: Column heads and per-joint axis labels of :func:`joint_overview_figure`.
_JOINT_COLUMNS = {
    "tracking": ("tracking: $q$ and reference $q_d$", "$q_{j}$ [deg]", "deg"),
    "error": ("tracking error $e = q_d - q$", "$e_{j}$ [deg]", "deg"),
    "torque": ("control torque $\\tau$", "$\\tau_{j}$ [N m]", "N m"),
    "tde": ("TDE error $h - \\hat h$", "$h_{j} - \\hat h_{j}$ [N m]", "N m"),
    "gain": ("adaptive gain $\\hat K$, eq. (10)", "$\\hat K_{j}$ [rad/s$^2$]", "rad/s^2"),
}


def _subscript(j: int) -> str:
    """Joint ``j``'s number as a math subscript: ``1``, ..., ``9``, then ``{10}`` (``$e_10$``
    would set only the 1 low)."""
    return str(j + 1) if j < 9 else f"{{{j + 1}}}"


def _check_events(owner: str, events) -> list:
    if events is None:
        return []
    if not isinstance(events, Mapping):
        raise ParameterTypeError(f"{owner}.events must be a mapping label -> time [s], got "
                                 f"{v.fmt(events)}", owner=owner, name="events", value=events)
    return [(str(label), v.check_number(owner, f"events[{label!r}]", t))
            for label, t in events.items()]


def _event_lines(ax, events) -> None:
    for _, te in events:
        ax.axvline(te, **_EVENT)


def _event_handles(events) -> list:
    return [(Line2D([], [], **_EVENT), f"{label} ($t$ = {te:g} s)") for label, te in events]


def _controller_handles(order, styles) -> list:
    # The proposed controller first: the reverse of the drawing order.
    return [(Line2D([], [], color=styles[name]["color"], lw=1.6), styles[name]["label"])
            for name in order[::-1]]


def _startup_view(ax, series, unit: str, startup: float | None) -> str | None:
    """Fit the y-range of ``ax`` to the bulk of the samples after the start-up.

    ``series`` is ``[(t, y), ...]``, the curves drawn. The start-up transient of the time
    delay estimate (the first ``startup`` seconds) and rare peaks can be many times larger
    than the rest of a run: when the full range is more than four times the 0.1 %-99.9 %
    quantile range of the samples after the start-up, the view is that range widened by 15 %.

    Returns:
        A note saying what the view leaves out, or None when it leaves nothing out.
    """
    ys = [np.asarray(y, dtype=float) for _, y in series]
    ts = [np.asarray(t, dtype=float) for t, _ in series]
    data = np.concatenate([y[np.isfinite(y)] for y in ys]) if ys else np.empty(0)
    if data.size == 0:
        return None
    t_end = max(float(t[-1]) for t in ts if t.size)
    base = data
    if startup is not None and t_end >= 2.0 * startup:
        late = np.concatenate([y[(t >= startup) & np.isfinite(y)]
                               for t, y in zip(ts, ys, strict=True)])
        base = late if late.size else data
    lo, hi = np.quantile(base, [_CLIP_QUANTILE, 1.0 - _CLIP_QUANTILE])
    view = _clipped_view(ax, lo, hi, float(data.min()), float(data.max()))
    if view is None:
        return None
    lo, hi, outside = view
    early_only = startup is not None and all(
        np.all(t[np.isfinite(y) & ((y > hi) | (y < lo))] < startup)
        for t, y in zip(ts, ys, strict=True))
    what = f"start-up (t < {startup:g} s)" if early_only else "peaks"
    return f"{what} outside view: {outside} {unit}"


def _torque_limit(ax, limit: float, series) -> str | None:
    """Draw ``±limit`` [N m]. The view reaches a limit only when the torque comes within half
    of it (else the lines would squash the signal); otherwise the returned note gives the peak
    as a share of the limit (and the lines, out of view, are not drawn)."""
    if not math.isfinite(limit):
        return None
    ys = [np.asarray(y, dtype=float) for _, y in series]
    data = np.concatenate([y[np.isfinite(y)] for y in ys]) if ys else np.empty(0)
    if data.size == 0:
        return None
    lo, hi = ax.get_ylim()
    top, bottom = float(data.max()), float(data.min())
    if top >= 0.5 * limit:
        hi = max(hi, 1.08 * limit)
    if bottom <= -0.5 * limit:
        lo = min(lo, -1.08 * limit)
    ax.set_ylim(lo, hi)
    if lo <= -limit or hi >= limit:
        ax.axhline(limit, **_LIMIT)
        ax.axhline(-limit, **_LIMIT)
        return None
    peak = max(abs(top), abs(bottom))
    return f"limit ±{limit:g} N m not in view (peak {peak / limit:.0%})"


def _joint_signal(ax, kind: str, results, order, styles, j: int, smooth, smooth_window: float,
                  startup: float | None, columns: int) -> tuple[list, list]:
    """Draw joint ``j``'s ``kind`` signal of every run, decimated to ``columns`` time columns.

    Returns:
        The curves drawn ``[(t, y), ...]`` (every sample, for fitting the view) and the notes
        for the panel.
    """
    unit = _JOINT_COLUMNS[kind][2]
    series = [(name, _panel_series(kind, results[name], j)) for name in order]
    series = [(name, y) for name, y in series if y is not None]
    if not series:
        _empty_note(ax, "no time delay estimate for these controllers")
        return [], []
    smoothed = _smoothed_series(kind, results, series, smooth, smooth_window)
    notes = []
    if smoothed:
        curves, width = _draw_envelopes(ax, results, smoothed, styles, smooth_window)
        raw = np.concatenate([y[np.isfinite(y)] for _, y in series])
        notes += [_band_words(smooth_window, width, short=True),
                  f"raw: {fmt_number(raw.min())} to {fmt_number(raw.max())} {unit}"]
    else:
        curves = _draw_stacked(ax, results, series, styles, columns)
    # Only the averages are drawn when smoothed, so the view is fitted to their bands.
    note = _startup_view(ax, curves, unit, startup)
    if note:
        notes.append(note)
    return curves, notes


def _joint_gain(ax, results, order, styles, j: int, columns: int) -> bool:
    """Draw joint ``j``'s ``K_hat`` of every adaptive run (decimated to ``columns`` time
    columns) and its bounds; True if any."""
    bounds = set()
    drawn = False
    for name in order:
        res = results[name]
        K = np.asarray(res.K_hat, dtype=float)[:, j]
        if not np.isfinite(K).any():
            continue
        _line(ax, *decimate(res.t, K, columns), styles[name], 2.0 + 0.1 * order.index(name))
        drawn = True
        ctrl = getattr(res, "settings", {}).get("controller", {})
        for key in ("K_min", "K_max"):
            vals = ctrl.get(key)
            if vals is not None:
                arr = np.atleast_1d(np.asarray(vals, dtype=float))
                bounds.add(float(arr[j] if arr.size > j else arr[-1]))
    if not drawn:
        _empty_note(ax, "no adaptive gain")
        return False
    for b in sorted(bounds):
        ax.axhline(b, **_BOUND)
    if bounds:
        lo, hi = min(bounds), max(bounds)
        pad = 0.08 * max(hi - lo, 1.0)
        ax.set_ylim(lo - pad, hi + pad)
    return True


def joint_overview_figure(results: Mapping, *, title: str | None = None, torque_limit=None,
                          events: Mapping | None = None, startup: float | None = 1.0,
                          smooth: bool | str = "auto", smooth_window: float = 0.1,
                          tracking: bool = False, joint_names=None,
                          dpi: int = 110, width: float | None = None,
                          height: float | None = None) -> Figure:
    """The overview of a run on an arm with any number of joints: one row per joint.

    Columns: with ``tracking``, the angle ``q_j`` of every run and the reference ``q_dj``
    (dashed black) [deg]; tracking error ``e_j = q_dj - q_j`` [deg]; torque ``tau_j`` [N m]
    with the torque limit ``+-tau_max,j`` (dashed red); the TDE error ``h_j - h_hat_j`` [N m]
    (only when some run has a time delay estimate); the adaptive gain ``K_hat_j`` [rad/s^2]
    with its bounds ``K_min``, ``K_max`` (only when some run adapts it), a panel per joint.
    Every controller is overlaid, one colour each, and an event (the payload being picked up,
    say) is a dotted vertical line in every panel. The legend and the title head the figure;
    only the bottom row has time tick labels; each row is labelled with its joint's name.

    Readability: the y-range of the error, torque and TDE panels fits the samples after the
    start-up of the time delay estimate (the first ``startup`` seconds) when that transient
    or rare peaks would squash the rest (see the module docstring; the panel says what it
    leaves out); noise-dominated torque and TDE panels show moving averages as bands, as in
    :func:`case_figure`. A torque limit is inside the view only when the torque comes within
    half of it; otherwise the panel states the peak as a share of the limit.

    Args:
        results: controller name -> :class:`~tdcontrol.simulation.Result` (any object with the
            Result's arrays), all with the same number of joints ``n``.
        title: figure title.
        torque_limit: per-joint torque limit [N m], shape (n,), or None (no limit lines).
        events: label -> time [s], e.g. ``{"payload picked up": 5.0}``.
        startup: length of the start-up transient [s] that may be left out of the view
            (None: only rare peaks are).
        smooth: ``"auto"``, True or False, as for :func:`case_figure`.
        smooth_window: length of the centred moving average [s].
        tracking: add the column of the angles and their reference (first column).
        joint_names: the row labels, ``n`` names or a plant with ``joint_names``; default
            the names the runs record (a MuJoCo plant's, in the settings), else ``joint 1``,
            ``joint 2``, ...
        dpi: resolution [dots per inch].
        width: width [in]; default 14 in, or ``1.2 + 3.2`` in per column with more than four
            columns.
        height: height [in]; default ``1.0 + 1.75 n``.

    Returns:
        A :class:`matplotlib.figure.Figure`; its axes row by row (joint 1 first), column by
        column within a row.

    Raises:
        ParameterTypeError: ``results`` is not a non-empty mapping of results, or bad
            ``events``.
        ParameterError: the results differ in their number of joints, or a bad option.
    """
    owner = "joint_overview_figure"
    results = _check_results(owner, results)
    smooth_window = _check_smooth(owner, smooth, smooth_window)
    n = _common_joints(owner, results)
    limit = None
    if torque_limit is not None:
        limit = v.check_per_joint(owner, "torque_limit", torque_limit, n, lo=0.0, lo_open=True)
    events = _check_events(owner, events)
    if startup is not None:
        startup = v.check_number(owner, "startup", startup, lo=0.0, lo_open=True)
    tracking = v.check_bool(owner, "tracking", tracking)
    labels = _joint_labels(owner, results, n, joint_names)
    dpi, width, height = _check_size(owner, dpi, width, height)
    styles = _styles(results)
    order = _drawing_order(results, styles)
    columns = (["tracking"] if tracking else []) + _overview_columns(results, n)
    width = width or max(14.0, 1.2 + 3.2 * len(columns))
    fig = _new_figure(width, height or 1.0 + 1.75 * n, dpi, layout=None)
    grid = fig.add_gridspec(n, len(columns))
    # At least two time columns per pixel of a panel.
    signal = {"smooth": smooth, "smooth_window": smooth_window, "startup": startup,
              "columns": 2 * int(width * dpi)}
    bounded, limit_in_view = _overview_panels(fig, grid, labels, columns, results, order,
                                              styles, limit, events, signal)
    pairs = ([(Line2D([], [], **_REFERENCE), _REFERENCE["label"])] if tracking else []) \
        + _controller_handles(order, styles) + _event_handles(events)
    if limit_in_view:  # a legend entry only for lines that are in view somewhere
        pairs.append((Line2D([], [], **_LIMIT), "torque limit"))
    if bounded:
        pairs.append((Line2D([], [], **_BOUND), "$K_{min}$, $K_{max}$"))
    _layout(fig, grid, _figure_legend(fig, pairs, title, ncol=4))
    return fig


def _overview_columns(results, n: int) -> list:
    """The columns of :func:`joint_overview_figure` after the tracking one: error and torque,
    the TDE error when some run has a time delay estimate, the adaptive gain when some run
    adapts one."""
    columns = ["error", "torque"]
    if any(_panel_series("tde", res, j) is not None for res in results.values()
           for j in range(n)):
        columns.append("tde")
    if any(np.isfinite(np.asarray(res.K_hat, dtype=float)).any() for res in results.values()):
        columns.append("gain")
    return columns


def _overview_panels(fig, grid, labels, columns, results, order, styles, limit, events,
                     signal: dict) -> tuple[bool, bool]:
    """The panels of :func:`joint_overview_figure`, a row per joint (labelled ``labels[j]``)
    and a column per kind of ``columns``, all on the time axis [s] of the first; the torque
    limit ``limit`` [N m] per joint (or None) and the ``events`` in every panel.

    Args:
        signal: the keyword arguments of :func:`_joint_signal` (``smooth``,
            ``smooth_window``, ``startup``, ``columns``).

    Returns:
        Whether a gain panel drew the bounds of ``K_hat``, and whether a torque limit is in
        view in some panel.
    """
    first = None
    n = len(labels)
    bounded = limit_in_view = False
    for j in range(n):
        for c, kind in enumerate(columns):
            ax = fig.add_subplot(grid[j, c], sharex=first)
            first = first or ax
            notes = []
            if kind == "gain":
                bounded |= _joint_gain(ax, results, order, styles, j, signal["columns"])
            elif kind == "tracking":
                _joint_tracking(ax, results, order, styles, j, signal["columns"])
            else:
                curves, notes = _joint_signal(ax, kind, results, order, styles, j, **signal)
                if kind == "torque" and limit is not None:
                    note = _torque_limit(ax, float(limit[j]), curves)
                    notes += [note] if note else []
                    limit_in_view |= note is None
            _event_lines(ax, events)
            head, ylabel, _ = _JOINT_COLUMNS[kind]
            ylabel = ylabel.replace("{j}", _subscript(j))
            if c == 0:
                ylabel = f"{labels[j]}\n{ylabel}"
            _finish_axis(ax, ylabel, head if j == 0 else "", xlabel=j == n - 1)
            if j < n - 1:
                ax.tick_params(labelbottom=False)
            _note(ax, notes)
    return bounded, limit_in_view


def _joint_tracking(ax, results, order, styles, j: int, columns: int) -> None:
    """Draw joint ``j``'s angle [deg] of every run over the reference of the first run (dashed
    black, on top), each decimated to ``columns`` time columns."""
    first = next(iter(results.values()))
    ax.plot(*decimate(first.t, np.rad2deg(first.q_d[:, j]), columns), **_REFERENCE,
            zorder=10)
    _draw_stacked(ax, results, [(name, _panel_series("tracking", results[name], j))
                                for name in order], styles, columns)


def _layout(fig, grid, legend) -> None:
    """:func:`~tdcontrol.plotting.layout.fixed_layout`, then make the texts of every panel
    fit its width and height (:func:`_fit_titles`, :func:`_fit_ylabels`) and lay out again if
    that changed any."""
    fixed_layout(fig, grid, legend)
    if _fit_titles(fig, grid) | _fit_ylabels(fig, grid):
        fixed_layout(fig, grid, legend)


def _grid_axes(fig, grid):
    for ax in fig.axes:
        spec = ax.get_subplotspec()
        if spec is not None and spec.get_gridspec() is grid:
            yield ax, spec


def _text_width(renderer, line: str, *, prop) -> float:
    """Width [px] of one line of text, math included."""
    return renderer.get_text_width_height_descent(line, prop, ismath=is_math_text(line))[0]


#: Words that stay with the word before them when a text is wrapped: units and what closes.
_GLUED = re.compile(r"^(N|m|s|deg|rad/s\^2|%)[),;:]*$")


def _wrap(line: str, room: float, width) -> list[str]:
    """``line`` broken at spaces into lines no wider than ``room`` (``width(text)`` measures
    one) where it can be: never inside ``$...$`` math, never between a number and its unit."""
    words = []
    for word in line.split(" "):
        inside = sum(w.count("$") for w in words) % 2 == 1 if words else False
        if words and (inside or _GLUED.match(word)):
            words[-1] += " " + word
        else:
            words.append(word)
    lines = []
    for word in words:
        if lines and width(lines[-1] + " " + word) <= room:
            lines[-1] += " " + word
        else:
            lines.append(word)
    return lines


def _fit_titles(fig, grid) -> bool:
    """Wrap each panel title (the head on the left, the note on the right) that is wider
    than its panel onto more lines, so that it cannot run into its neighbour's or off the
    figure, keeping the left title lifted above the note (:func:`_note`). Call it after
    :func:`~tdcontrol.plotting.layout.fixed_layout`; True when a title changed (lay out
    again)."""
    renderer = fig.canvas.get_renderer()
    changed = False
    for ax, _ in _grid_axes(fig, grid):
        room = ax.get_window_extent(renderer).width
        note, head = ax._right_title, ax._left_title
        note_lines = note.get_text().split("\n") if note.get_text() else []
        head_lines = head.get_text().rstrip("\n").split("\n") if head.get_text() else []

        width = functools.partial(_text_width, renderer, prop=note.get_fontproperties())
        head_width = functools.partial(_text_width, renderer, prop=head.get_fontproperties())

        if any(width(x) > room for x in note_lines):
            note_lines = [part for x in note_lines for part in _wrap(x, room, width)]
            note.set_text("\n".join(note_lines))
            changed = True
        elif not any(head_width(x) > room for x in head_lines):
            continue
        if head_lines:
            head_lines = [part for x in head_lines for part in _wrap(x, room, head_width)]
            lift = "\n" * len(note_lines) if note_lines else ""
            head.set_text("\n".join(head_lines) + lift)
            changed = True
    return changed


def _fit_ylabels(fig, grid) -> bool:
    """Break each y label line that runs longer than its panel is high, so that it cannot
    reach into the next row's label: a joint's name heading the first panel of a row at an
    ``_``, ``-``, ``.`` or space near its middle, a quantity before its unit. Call it after
    :func:`~tdcontrol.plotting.layout.fixed_layout`; True when a label changed (lay out
    again)."""
    renderer = fig.canvas.get_renderer()
    changed = False
    for ax, spec in _grid_axes(fig, grid):
        label = ax.yaxis.label
        lines = label.get_text().split("\n")
        room = 0.95 * ax.get_window_extent(renderer).height
        prop = label.get_fontproperties()
        out = []
        for k, line in enumerate(lines):
            if _text_width(renderer, line, prop=prop) <= room:
                out.append(line)
            elif k == 0 and len(lines) >= 2 and spec.colspan.start == 0 \
                    and not is_math_text(line):
                cuts = [i + 1 for i, ch in enumerate(line[:-1]) if ch in "_-. "]
                cut = min(cuts, key=lambda i: abs(i - len(line) / 2)) if cuts \
                    else len(line) // 2
                out += [line[:cut].rstrip(), line[cut:].lstrip()]
            elif " [" in line:
                quantity, unit = line.rsplit(" [", 1)
                out += [quantity, "[" + unit]
            else:
                out.append(line)
        if out != lines:
            label.set_text("\n".join(out))
            changed = True
    return changed


def result_figure(result, *, title: str | None = None, **kwargs) -> Figure:
    """A quick look at one run (what :meth:`tdcontrol.Result.plot` draws): the
    :func:`joint_overview_figure` of that run alone, one row per joint.

    Args:
        result: a :class:`~tdcontrol.simulation.Result`.
        title: figure title; default the controller's name, status and duration.
        **kwargs: passed on to :func:`joint_overview_figure` (``torque_limit``, ``events``,
            ``width``...); ``startup`` defaults to None (nothing left out of the view).

    Returns:
        A :class:`matplotlib.figure.Figure`.
    """
    name = getattr(result, "controller", "") or "run"
    kwargs.setdefault("startup", None)  # a quick look shows the start-up too
    if title is None:
        t = np.asarray(result.t)
        title = f"{name}: {t[-1] - t[0]:g} s, status {getattr(result, 'status', 'ok')}"
    return joint_overview_figure({name: result}, title=title, **kwargs)


def joint_zoom_figure(results: Mapping, windows, *, title: str | None = None,
                      events: Mapping | None = None, joint_names=None, dpi: int = 110,
                      width: float | None = None, height: float | None = None) -> Figure:
    """The tracking errors of an arm with any number of joints in time windows: one row per
    joint, one column per window.

    Each panel shows ``e_j = q_dj - q_j`` [deg] of every controller inside its window, the
    y-range fitted to those samples; an event inside a window is a dotted vertical line.

    Args:
        results: controller name -> Result, all with the same number of joints ``n``.
        windows: a mapping label -> ``(t0, t1)`` [s] (``{"before payload": (1, 5), ...}``) or
            a sequence of ``(t0, t1)``.
        title: figure title.
        events: label -> time [s].
        joint_names: the row labels, as for :func:`joint_overview_figure`.
        dpi: resolution [dots per inch].
        width, height: size [in]; default ``0.9 + 3.4`` per window and ``1.0 + 1.55 n``.

    Returns:
        A :class:`matplotlib.figure.Figure`; its axes row by row (joint 1 first).

    Raises:
        ParameterTypeError: bad ``results``, ``windows`` or ``events``.
        ParameterError: a window with ``t0 >= t1`` or outside every run.
    """
    owner = "joint_zoom_figure"
    results = _check_results(owner, results)
    wins = _check_windows(owner, windows)
    events = _check_events(owner, events)
    dpi, width, height = _check_size(owner, dpi, width, height)
    n = _common_joints(owner, results)
    labels = _joint_labels(owner, results, n, joint_names)
    styles = _styles(results)
    order = _drawing_order(results, styles)
    fig = _new_figure(width or 0.9 + 3.4 * len(wins), height or 1.0 + 1.55 * n, dpi,
                      layout=None)
    columns = 2 * int(fig.get_figwidth() * dpi)  # at least two columns per pixel of a panel
    grid = fig.add_gridspec(n, len(wins))
    tops = {}
    for j in range(n):
        for c, (label, t0, t1) in enumerate(wins):
            ax = fig.add_subplot(grid[j, c], sharex=tops.get(c))
            tops.setdefault(c, ax)
            _window_errors(ax, results, order, styles, j, t0, t1, owner, c, columns)
            ax.set_xlim(t0, t1)
            ax.axhline(0.0, color="0.5", lw=0.6, zorder=0)
            # An event on a window's edge would hide under the spine: only those inside.
            _event_lines(ax, [(lab, te) for lab, te in events if t0 < te < t1])
            head = ""
            if j == 0:
                head = f"$t \\in [{t0:g}, {t1:g}]$ s"
                if label:
                    head = f"{label}: {head}"
            ylabel = f"{labels[j]}\n$e_{_subscript(j)}$ [deg]" if c == 0 else ""
            _finish_axis(ax, ylabel, head, xlabel=j == n - 1)
            if j < n - 1:
                ax.tick_params(labelbottom=False)
    pairs = _controller_handles(order, styles) + _event_handles(
        [(lab, te) for lab, te in events if any(t0 < te < t1 for _, t0, t1 in wins)])
    _layout(fig, grid, _figure_legend(fig, pairs, title, ncol=3))
    return fig


def save_figure(fig: Figure, path, formats: Sequence[str] = ("png",)) -> list[Path]:
    """Write ``fig`` once per format: ``path`` with the suffix ``.png``, ``.pdf`` or ``.svg``.

    Each file is first written to a temporary file in the target's directory and then moved
    over the target with :func:`os.replace`, so an interrupted call leaves the previous file
    (or none), never a partial figure, and no temporary file.

    Args:
        fig: the figure.
        path: target path; an existing suffix is replaced.
        formats: any of :data:`FORMATS`.

    Returns:
        The paths written, in the order of ``formats``.
    """
    formats = [v.check_choice("save_figure", "formats", f, FORMATS) for f in formats]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        target = path.with_suffix("." + fmt)
        _atomic_savefig(fig, target, fmt)
        written.append(target)
    return written


def _window_errors(ax, results, order, styles, j, t0, t1, owner, index, columns: int) -> None:
    """Draw joint ``j``'s tracking error [deg] of every run inside the window ``[t0, t1]``,
    decimated to ``columns`` time columns (:func:`~tdcontrol.plotting.decimate.decimate`)."""
    drawn = []
    for name in order:
        t = np.asarray(results[name].t)
        slack = 1e-9 * max(1.0, abs(t0), abs(t1))  # keep grid points such as 6.2 s
        keep = (t >= t0 - slack) & (t <= t1 + slack)
        if keep.any():
            drawn.append((name, t[keep], np.rad2deg(results[name].error[keep, j])))
    stack = _stacking([(name, y) for name, _, y in drawn])
    for name, t, y in drawn:
        _line(ax, *decimate(t, y, columns), styles[name], stack[name])
    if not drawn:
        raise ParameterError(f"{owner}.windows[{index}] = ({t0:g}, {t1:g}) s selects no sample "
                             "of any run", owner=owner, name="windows")


#: zlib level of the PNG files: level 3 takes half the time of the default 6 for files about
#: 5 % larger (a nine-panel overview: 356 instead of 340 KB).
_PNG_COMPRESSION = 3


def _savefig(fig: Figure, fh, fmt: str) -> None:
    extra = {"pil_kwargs": {"compress_level": _PNG_COMPRESSION}} if fmt == "png" else {}
    fig.savefig(fh, format=fmt, metadata=_metadata(fmt), **extra)


def _atomic_savefig(fig: Figure, target: Path, fmt: str) -> None:
    with _atomic.atomic_path(target) as tmp, open(tmp, "xb") as fh:
        _savefig(fig, fh, fmt)


def _metadata(fmt: str) -> dict | None:
    # Without a fixed date the PDF and SVG bytes would change on every run.
    if fmt == "pdf":
        return {"CreationDate": None, "Creator": "tdcontrol"}
    if fmt == "svg":
        return {"Date": None, "Creator": "tdcontrol"}
    return {"Software": "tdcontrol"}


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG bytes (for embedding, e.g. base64 in an HTML report)."""
    buf = io.BytesIO()
    _savefig(fig, buf, "png")
    return buf.getvalue()
