"""Figures of deployment: the real-time loop check's histograms and RMSE against loop delay."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from ..errors import ParameterTypeError
from .figures import _check_size, _empty_note, _new_figure, _styles
from .studies import _check_text, _metric_label, _per_run

__all__ = ["rt_check_figure", "delay_figure"]

def rt_check_figure(result, *, title: str | None = None, dpi: int = 110, width: float = 8.0,
                    height: float = 3.4) -> Figure:
    """Histograms of a :func:`tdcontrol.deploy.rt_check` run: the loop period and the step
    latency [us], log-scaled counts, with p50, p99, p99.9 and the maximum marked.

    Args:
        result: an :class:`~tdcontrol.deploy.RtCheckResult`.
        title: the figure title; default names the controller, plant and rate.
        dpi, width, height: resolution [dots per inch] and size [in].

    Returns:
        A :class:`matplotlib.figure.Figure` with two axes.
    """
    owner = "rt_check_figure"
    for attr in ("period_us", "step_us", "rate", "missed", "samples"):
        if not hasattr(result, attr):
            raise ParameterTypeError(f"{owner}.result must be an RtCheckResult, got "
                                     f"{type(result).__name__}", owner=owner, name="result",
                                     value=result)
    dpi, width, height = _check_size(owner, dpi, width, height)
    fig = _new_figure(width, height, dpi)
    target = 1e6 / result.rate
    panels = (("loop period", result.period_us, target),
              ("Controller.step latency", result.step_us, None))
    for index, (label, data, ideal) in enumerate(panels):
        ax = fig.add_subplot(1, 2, index + 1)
        data = np.asarray(data, dtype=float)
        data = data[np.isfinite(data)]
        if data.size == 0:
            _empty_note(ax, "no samples")
            continue
        lo, hi = float(np.min(data)), float(np.max(data))
        bins = np.linspace(lo, hi if hi > lo else lo + 1.0, 80)
        ax.hist(data, bins=bins, color="#1f77b4", alpha=0.8)
        ax.set_yscale("log")
        marks = zip(("p50", "p99", "p99.9", "max"),
                    (*np.percentile(data, (50.0, 99.0, 99.9)), hi),
                    ("#2ca02c", "#ff7f0e", "#d62728", "black"), strict=True)
        for name, value, colour in marks:
            ax.axvline(value, color=colour, lw=1.0, ls="--", label=f"{name} {value:.1f} us")
        if ideal is not None:
            ax.axvline(ideal, color="grey", lw=1.0, label=f"period {ideal:.0f} us")
        ax.set_xlabel(f"{label} [us]")
        ax.set_ylabel("samples")
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.legend(fontsize=7)
    fig.suptitle(title or (f"rt-check: {result.controller}, {result.n} joints, {result.plant}, "
                           f"{result.rate:g} Hz, {result.missed} of {result.samples} deadlines "
                           "missed"), fontsize=10)
    return fig


def delay_figure(delays, rmse: Mapping, *, title: str = "", dpi: int = 110, width: float = 6.0,
                 height: float = 4.0) -> Figure:
    """Tracking RMSE against the loop delay [samples], one line per controller.

    Args:
        delays: the delays [samples], shape (D,).
        rmse: controller name -> RMSE [rad] at each delay, shape (D,); NaN where the run
            diverged (drawn as a cross at the top of the axes).
        title: the axes title (default "RMSE against delay"); " (x: diverged)" is added
            when a run diverged.
        dpi, width, height: resolution [dots per inch] and size [in].

    Returns:
        A :class:`matplotlib.figure.Figure` with one axes (log-scaled RMSE).
    """
    owner = "delay_figure"
    d = _per_run(owner, "delays", delays)
    curves = {name: _per_run(owner, f"rmse[{name!r}]", y, d.size) for name, y in rmse.items()}
    title = _check_text(owner, "title", title)
    dpi, width, height = _check_size(owner, dpi, width, height)
    styles = _styles(list(curves))
    fig = _new_figure(width, height, dpi)
    ax = fig.add_subplot()
    finite = [y[np.isfinite(y)] for y in curves.values()]
    top = max((float(np.max(y)) for y in finite if y.size), default=1.0)
    for name, y in curves.items():
        st = styles[name]
        ax.plot(d, y, "o-", ms=3, color=st["color"], lw=st["lw"], label=st["label"])
        bad = ~np.isfinite(y)
        if bad.any():
            ax.plot(d[bad], np.full(bad.sum(), top), "x", color=st["color"], ms=7)
    ax.set_yscale("log")
    ax.set_xlabel("delay [samples]")
    ax.set_ylabel(_metric_label("rmse"))
    diverged = any(not np.all(np.isfinite(y)) for y in curves.values())
    ax.set_title((title or "RMSE against delay") + (" (x: diverged)" if diverged else ""),
                 fontsize=10, loc="left")
    ax.grid(True, which="both", lw=0.4, alpha=0.5)
    ax.legend(fontsize=8)
    return fig
