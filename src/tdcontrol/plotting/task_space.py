"""Figures of task-space runs: the end effector against its reference (``x``, ``x_d``)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..errors import ParameterError
from .figures import (
    _REFERENCE,
    _check_events,
    _check_results,
    _check_size,
    _controller_handles,
    _drawing_order,
    _event_handles,
    _event_lines,
    _figure_legend,
    _finish_axis,
    _new_figure,
    _styles,
)
from .studies import _check_text

__all__ = ["end_effector_figure"]

_AXIS_NAMES = ("x", "y", "z")


def end_effector_figure(results: Mapping, *, title: str | None = None, events=None,
                        dpi: int = 110, width: float | None = None,
                        height: float | None = None) -> Figure:
    """End-effector tracking of task-space runs (or joint-space runs given ``x``, ``x_d``).

    Top row: each Cartesian coordinate that the reference moves along, ``x_d`` (dashed) and
    every run's ``x`` [mm]. Bottom row: the distance ``|x_d - x|`` [mm] on a log scale, and the
    path in the plane of the reference's two widest coordinates.

    Args:
        results: ``{controller name: Result}``, each with ``x`` and ``x_d`` (N+1, 3) [m]; the
            reference is taken from the first.
        title: figure title.
        events: ``{label: t}`` [s] drawn as vertical lines (a payload, say).
        dpi, width, height: figure size [in] (default 11 x 6.5).
    """
    owner = "end_effector_figure"
    results = _check_results(owner, results)
    for name, res in results.items():
        if getattr(res, "x", None) is None or getattr(res, "x_d", None) is None:
            raise ParameterError(f"{owner}.results[{name!r}] has no end-effector series x, x_d "
                                 "(a joint-space run: add them with dataclasses.replace)",
                                 owner=owner, name="results")
    title = None if title is None else _check_text(owner, "title", title)
    dpi, width, height = _check_size(owner, dpi, width, height)
    events = _check_events(owner, events)
    styles = _styles(results)
    order = _drawing_order(results, styles)
    first = results[next(iter(results))]
    x_d = first.x_d * 1000.0
    span = np.ptp(x_d, axis=0)
    moving = [i for i in range(3) if span[i] > 1e-9 * max(1.0, float(np.abs(x_d).max()))]
    moving = moving or [0]
    fig = _new_figure(width or 11.0, height or 6.5, dpi)
    # Coordinates along the top, the error below them, the path on the right over both rows.
    m = len(moving)
    grid = fig.add_gridspec(2, m + 1, width_ratios=[1.0] * m + [1.1])
    for col, i in enumerate(moving):
        ax = fig.add_subplot(grid[0, col])
        ax.plot(first.t, x_d[:, i], **{k: val for k, val in _REFERENCE.items() if k != "label"})
        for name in order:
            res, st = results[name], styles[name]
            ax.plot(res.t, res.x[:, i] * 1000.0, color=st["color"], lw=st["lw"],
                    zorder=st["z"])
        _event_lines(ax, events)
        _finish_axis(ax, f"${_AXIS_NAMES[i]}$ [mm]", f"end effector, {_AXIS_NAMES[i]}", True)
    ax = fig.add_subplot(grid[1, :m])
    positive = []
    for name in order:
        res, st = results[name], styles[name]
        dist = np.linalg.norm(res.x_d - res.x, axis=1) * 1000.0
        positive.append(dist[dist > 0])
        ax.plot(res.t, np.where(dist > 0, dist, np.nan), color=st["color"], lw=st["lw"],
                zorder=st["z"])
    ax.set_yscale("log")
    values = np.concatenate(positive)
    if values.size:
        # The first samples start on the reference (error ~ 0): keep them from stretching the
        # log axis over many empty decades.
        ax.set_ylim(bottom=max(0.5 * float(np.quantile(values, 0.005)),
                               1e-3 * float(np.median(values))))
    _event_lines(ax, events)
    _finish_axis(ax, r"$|x_d - x|$ [mm]", "position error (log scale)", True)
    wide = sorted(np.argsort(span)[-2:]) if len(moving) >= 2 else [moving[0], moving[0]]
    ax = fig.add_subplot(grid[:, -1])
    ax.plot(x_d[:, wide[0]], x_d[:, wide[1]], color="black", ls="--", lw=1.0)
    for name in order:
        res, st = results[name], styles[name]
        ax.plot(res.x[:, wide[0]] * 1000.0, res.x[:, wide[1]] * 1000.0, color=st["color"],
                lw=st["lw"], zorder=st["z"])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"${_AXIS_NAMES[wide[0]]}$ [mm]", fontsize=9)
    ax.set_title(f"path in the {_AXIS_NAMES[wide[0]]}-{_AXIS_NAMES[wide[1]]} plane",
                 fontsize=9.5, loc="left")
    ax.set_ylabel(f"${_AXIS_NAMES[wide[1]]}$ [mm]", fontsize=9)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.tick_params(labelsize=8)
    handles = [(Line2D([], [], color="black", ls="--", lw=1.0), "reference $x_d$")]
    handles += _controller_handles(order, styles) + _event_handles(events)
    _figure_legend(fig, handles, title, ncol=4)
    return fig
