"""The figure of the robustness study (:mod:`tdcontrol.studies.robustness`): every law's
tracking RMSE and torque total variation against the size of each effect.

It is drawn from the study's document (:meth:`RobustnessStudy.to_dict
<tdcontrol.studies.robustness.RobustnessStudy.to_dict>`, plain data), so that a document read
back from ``robustness.json`` draws the same figure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from ..errors import ParameterTypeError
from .figures import _ALPHA, _figure_legend, _layout, _new_figure, _styles

__all__ = ["robustness_figure"]

#: Panels per row of the grid (each effect has an RMSE panel above a torque-TV panel).
COLUMNS = 3
#: Where a diverged run is drawn, in axes coordinates (the top of the panel).
_DIVERGED_Y = 0.96


def _floats(values) -> np.ndarray:
    return np.array([np.nan if x is None else float(x) for x in values], dtype=float)


def _decade(x, _pos=None) -> str:
    """A log axis's tick label in one plain format: ``0.01``, ``100``, ``1e-05``, ``1e+06``."""
    return f"{x:g}" if 1e-4 <= x < 1e5 else f"{x:.0e}"


def _log_scale(ax, values) -> None:
    """A log y axis over whole decades when every finite value is positive (so that at least
    two labelled ticks are in view), labelled in plain numbers; else linear."""
    finite = values[np.isfinite(values)]
    if not finite.size or not np.all(finite > 0):
        return
    ax.set_yscale("log")
    lo = 10.0 ** math.floor(math.log10(finite.min()) + 1e-9)
    hi = 10.0 ** math.ceil(math.log10(finite.max()) - 1e-9)
    if hi <= lo:
        hi = lo * 10.0
    ax.set_ylim(lo / 1.25, hi * 1.25)
    ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=12))
    ax.yaxis.set_major_formatter(FuncFormatter(_decade))
    ax.yaxis.set_minor_formatter(NullFormatter())


def robustness_figure(document: Mapping, *, title: str | None = None, dpi: int = 110):
    """The robustness study's figure: per effect, the RMSE [rad] (log scale) of every law
    against the level of the ladder (above) and the torque's total variation [N m] (below).

    The x axis is the ladder's levels in order of harshness (the ideal plant first; for the
    encoder and the actuator the counts and the bandwidth decrease to the right). A ring marks
    the level at which a law breaks (its RMSE exceeds the threshold times its ideal RMSE); a
    cross at the top of a panel marks a run that diverged. An effect the plant refused is a
    panel saying so.

    Args:
        document: a :meth:`~tdcontrol.studies.robustness.RobustnessStudy.to_dict` document.
        title: the figure's title (default: the robot and the rule).
        dpi: the figure's resolution.

    Returns:
        A :class:`matplotlib.figure.Figure`.
    """
    if not isinstance(document, Mapping) or "results" not in document:
        raise ParameterTypeError("robustness_figure.document must be a robustness study's "
                                 f"document (RobustnessStudy.to_dict()), got "
                                 f"{type(document).__name__}", owner="robustness_figure",
                                 name="document", value=document)
    effects = list(document["effects"])
    laws = list(document["controllers"])
    styles = _styles(laws)
    cols = max(1, min(COLUMNS, len(effects)))
    block_rows = math.ceil(len(effects) / cols)
    fig = _new_figure(4.4 * cols + 0.4, 5.0 * block_rows + 1.1, dpi, layout=None)
    grid = fig.add_gridspec(2 * block_rows, cols)
    for k, effect in enumerate(effects):
        r, c = divmod(k, cols)
        ax = fig.add_subplot(grid[2 * r, c])
        ax_tv = fig.add_subplot(grid[2 * r + 1, c], sharex=ax)
        _effect_panels(ax, ax_tv, document, effect, laws, styles)
    pairs = [(Line2D([], [], color=styles[law]["color"], lw=1.2, marker="o", ms=3),
              styles[law]["label"]) for law in laws]
    pairs += [(Line2D([], [], ls="", marker="o", ms=9, mfc="none", mec="black", mew=1.2),
               f"breaks (RMSE > {document['threshold']:g} x ideal)"),
              (Line2D([], [], ls="", marker="x", ms=7, color="black", mew=1.5), "diverged")]
    robot = document["robot"]
    where = ("the paper's two-link arm (case 1)" if document.get("scenario") is None
             else f"{robot} ({document['scenario']})")
    text = title or (f"Robustness of every law on {where}: tracking RMSE and torque total "
                     f"variation against the size of each effect, {document['duration_s']:g} s "
                     "runs")
    _layout(fig, grid, _figure_legend(fig, pairs, text, ncol=4))
    return fig


def _effect_panels(ax, ax_tv, document, effect, laws, styles) -> None:
    """One effect's two panels: RMSE above, torque total variation below."""
    info = document["effects"][effect]
    labels = info["labels"]
    x = np.arange(len(labels))
    refused = [law for law in laws if document["results"][law][effect]["not_run"]]
    drawn = [law for law in laws if law not in refused]
    everything = []
    for law in drawn:
        rec = document["results"][law][effect]
        st = styles[law]
        y = _floats(rec["rmse_rad"])
        tv = _floats(rec["torque_tv_Nm"])
        everything.append(y)
        ax.plot(x, y, "-o", color=st["color"], lw=st.get("lw", 1.0), ms=3, alpha=_ALPHA,
                zorder=st.get("z", 1))
        ax_tv.plot(x, tv, "-o", color=st["color"], lw=0.9, ms=2.5, alpha=_ALPHA,
                   zorder=st.get("z", 1))
        b = rec["breaking_index"]
        if b is not None and np.isfinite(y[b]):
            ax.plot([x[b]], [y[b]], "o", ms=9, mfc="none", mec=st["color"], mew=1.4,
                    zorder=10)
        bad = [i for i, s in enumerate(rec["status"]) if s == "diverged"]
        if bad:
            ax.plot(x[bad], [_DIVERGED_Y] * len(bad), "x", color=st["color"], ms=7, mew=1.5,
                    transform=ax.get_xaxis_transform(), clip_on=False, zorder=11)
    if everything:
        _log_scale(ax, np.concatenate(everything))
        tvs = np.concatenate([_floats(document["results"][law][effect]["torque_tv_Nm"])
                              for law in drawn])
        _log_scale(ax_tv, tvs)
    else:
        reason = document["results"][refused[0]][effect]["not_run"] if refused else ""
        ax.text(0.5, 0.5, "not run on this plant\n" + _wrap(reason, 60), ha="center",
                va="center", transform=ax.transAxes, fontsize=7, color="0.3")
    ax.set_title(f"{effect}", fontsize=10, loc="left")
    if refused and drawn:
        ax.set_title("not run: " + ", ".join(refused), fontsize=7, loc="right", color="0.3")
    ax.set_ylabel("RMSE [rad]", fontsize=8)
    ax_tv.set_ylabel("torque TV [N m]", fontsize=8)
    ax_tv.set_xticks(x, labels, fontsize=7)
    ax_tv.set_xlabel(f"{info['parameter']} [{info['unit']}], harsher to the right", fontsize=8)
    ax.tick_params(labelbottom=False, labelsize=7)
    ax_tv.tick_params(labelsize=7)
    for a in (ax, ax_tv):
        a.grid(True, lw=0.4, alpha=0.5)


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)[:4])
