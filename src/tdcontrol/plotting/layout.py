"""A fixed layout for the grids of panels of the run figures, in place of constrained layout.

Matplotlib's constrained layout measures the bounding box of every tick label, title and axis
label of every panel, in a separate pass before each draw; for the nine-panel overview that
was most of the time spent writing a figure. The run figures have a regular structure (a grid
of panels, titles above them, tick labels and axis labels to their left and below, a legend
headed by the figure title above the grid), so their layout can be computed once per figure
from a few measurements instead:

* above each row: the tallest title (left, centre or right) of its panels and any legend
  placed above a panel, plus matplotlib's title pad;
* below each row: the height of one tick label when the row shows x tick labels, plus its
  x axis label;
* left of each column: the widest y tick label (the locator's tick values formatted by the
  axis's formatter, measured as text) plus the y axis label;
* right of each column: texts placed beyond a panel's right edge (the ``K_max`` label of
  the gain panel) or, at least, half a tick label (the last x tick label overhangs the axis);
* the figure legend on top, measured once.

Only text extents are measured (font metrics, no drawing): laying out the nine-panel overview
takes about 15 ms of CPU, where constrained layout added 0.7-1.0 s to saving it.
"""

from __future__ import annotations

import numpy as np
from matplotlib import rcParams
from matplotlib.font_manager import FontProperties

__all__ = ["fixed_layout", "LEGEND_TOP"]

#: Free border around the figure [in].
EDGE = 0.08
#: Where the top of the figure legend sits, as a gap below the figure's top edge [in].
LEGEND_TOP = EDGE
_TITLE_PAD = 6.0 / 72.0      # matplotlib's axes.titlepad [in]
_TICK_SPACE = (3.5 + 3.5) / 72.0   # major tick length + pad [in]
_LABEL_PAD = 4.0 / 72.0      # axes.labelpad [in]
_GAP = 0.12                  # extra air between neighbouring panels [in]


def _extent(artist, renderer) -> tuple[float, float]:
    """Width and height of an artist's window extent [in]."""
    box = artist.get_window_extent(renderer)
    return box.width / artist.figure.dpi, box.height / artist.figure.dpi


def _text_width(renderer, text: str, prop, dpi: float) -> float:
    width, _, _ = renderer.get_text_width_height_descent(text, prop, ismath=False)
    return width / dpi


def _ytick_width(ax, renderer) -> float:
    """Width [in] of the widest y tick label ``ax`` will show (0 when it shows none)."""
    if not ax.yaxis.get_tick_params(which="major").get("labelleft", True):
        return 0.0
    lo, hi = ax.get_ylim()
    values = ax.yaxis.get_major_locator().tick_values(min(lo, hi), max(lo, hi))
    values = [x for x in values if min(lo, hi) - 1e-12 * abs(hi - lo) <= x
              <= max(lo, hi) + 1e-12 * abs(hi - lo)]
    if not values:
        return 0.0
    formatter = ax.yaxis.get_major_formatter()
    formatter.set_locs(values)
    labels = [formatter(x, i) for i, x in enumerate(values)]
    # One extra character: the locator may pick other ticks once the panel has its size.
    widest = max(labels, key=len)
    return _text_width(renderer, widest + "0", _tick_font(ax.yaxis, "y"), ax.figure.dpi)


def _tick_font(axis, name: str) -> FontProperties:
    """The font of an axis's major tick labels, from its tick parameters (asking the axis for
    its tick labels would compute its ticks, the cost this layout avoids)."""
    size = axis.get_tick_params(which="major").get("labelsize",
                                                    rcParams[f"{name}tick.labelsize"])
    return FontProperties(size=size)


def _xtick_height(ax, renderer) -> float:
    """Height [in] of the x tick labels of ``ax`` below it (0 when it shows none)."""
    if not ax.xaxis.get_tick_params(which="major").get("labelbottom", True):
        return 0.0
    _, height, _ = renderer.get_text_width_height_descent("0123456789",
                                                          _tick_font(ax.xaxis, "x"),
                                                          ismath=False)
    return height / ax.figure.dpi + _TICK_SPACE


def _title_height(ax, renderer) -> float:
    """Height [in] above ``ax`` taken by its titles and a legend placed above it."""
    height = 0.0
    for title in (ax.title, ax._left_title, ax._right_title):
        if title.get_text():
            height = max(height, _extent(title, renderer)[1] + _TITLE_PAD)
    legend = ax.get_legend()
    if legend is not None:
        height = max(height, _extent(legend, renderer)[1] + _TITLE_PAD)
    return height


def _right_overhang(ax, renderer) -> float:
    """Width [in] of texts placed beyond the right edge of ``ax`` (axes x >= 1)."""
    width = 0.0
    for text in ax.texts:
        x = text.get_position()[0]
        if text.get_text() and not text.get_clip_on() and x >= 1.0:
            width = max(width, _extent(text, renderer)[0])
    return width


def fixed_layout(fig, grid, legend=None) -> None:
    """Place the panels of ``grid`` (a :class:`~matplotlib.gridspec.GridSpec` of ``fig``, all
    of whose axes are in ``fig.axes``) so that every title, tick label and axis label fits,
    with ``legend`` (a figure legend anchored at its upper centre ``LEGEND_TOP`` below the
    figure's top edge) above them. Rows get the same height, columns the same width; the gaps
    between rows and columns fit what sits between them.

    Call it once, after everything is drawn into the panels.
    """
    renderer = fig.canvas.get_renderer()
    width, height = fig.get_size_inches()
    rows, cols = grid.get_geometry()
    above, below = np.zeros(rows), np.zeros(rows)
    left, right = np.zeros(cols), np.zeros(cols)
    placed = []
    for ax in fig.axes:
        spec = ax.get_subplotspec()
        if spec is None or spec.get_gridspec() is not grid:
            continue
        r0, r1 = spec.rowspan.start, spec.rowspan.stop - 1
        c0, c1 = spec.colspan.start, spec.colspan.stop - 1
        placed.append((ax, r0, r1, c0, c1))
        above[r0] = max(above[r0], _title_height(ax, renderer))
        down = _xtick_height(ax, renderer)
        if ax.xaxis.label.get_text():
            down += _extent(ax.xaxis.label, renderer)[1] + _LABEL_PAD
        below[r1] = max(below[r1], down)
        side = _ytick_width(ax, renderer) + _TICK_SPACE
        if ax.yaxis.label.get_text():
            side += _extent(ax.yaxis.label, renderer)[0] + _LABEL_PAD
        left[c0] = max(left[c0], side)
        right[c1] = max(right[c1], _right_overhang(ax, renderer))
    legend_height = 0.0 if legend is None else _extent(legend, renderer)[1] + 0.06
    # The last x tick label is centred on a panel's right edge: half of it overhangs, into
    # the gap where the lowest y tick label of the next panel sits.
    overhang = _text_width(renderer, "00.00", FontProperties(size=8.0), fig.dpi) / 2.0
    right = np.maximum(right, overhang)
    top = LEGEND_TOP + legend_height + above[0]
    bottom = EDGE + below[-1]
    lead = EDGE + left[0]
    trail = EDGE + right[-1]
    row_gaps = [below[r] + above[r + 1] + _GAP for r in range(rows - 1)]
    col_gaps = [right[c] + left[c + 1] + _GAP for c in range(cols - 1)]
    panel_h = (height - top - bottom - sum(row_gaps)) / rows
    panel_w = (width - lead - trail - sum(col_gaps)) / cols
    if panel_h <= 0.0 or panel_w <= 0.0:  # too small a figure for its texts: leave it be
        return
    row_top = [height - top - sum(row_gaps[:r]) - r * panel_h for r in range(rows)]
    col_left = [lead + sum(col_gaps[:c]) + c * panel_w for c in range(cols)]
    for ax, r0, r1, c0, c1 in placed:
        x0, x1 = col_left[c0], col_left[c1] + panel_w
        y1, y0 = row_top[r0], row_top[r1] - panel_h
        ax.set_position([x0 / width, y0 / height, (x1 - x0) / width, (y1 - y0) / height])
