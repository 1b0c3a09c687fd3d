"""The fixed layout of the run figures: every text inside the figure, no text over another or
over a panel it does not belong to."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from tdcontrol import plotting
from tdcontrol.cases import paper
from tdcontrol.plotting import layout


@pytest.fixture(scope="module")
def runs():
    return {name: paper.run(2, name, duration=3.0, noise_variant="A")
            for name in ("antsm", "cntsm", "ntsm", "tdc")}


def _texts(fig):
    """Every text drawn, with its box [px]: a tick label only when its tick is in view
    (matplotlib keeps the labels of ticks out of view, at stale positions, undrawn)."""
    renderer = fig.canvas.get_renderer()
    tick_labels, drawn_labels = set(), set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                tick_labels.update((tick.label1, tick.label2))
            for tick in axis._update_ticks():  # the ticks a draw draws
                drawn_labels.update(label for label in (tick.label1, tick.label2)
                                    if label.get_visible())
    out = []
    for text in fig.findobj(Text):
        if text in tick_labels and text not in drawn_labels:
            continue
        if text.get_visible() and text.get_text().strip():
            out.append((text, _inked(text, text.get_window_extent(renderer))))
    return out


def _inked(text, box):
    """The box of a text's lines without its trailing empty lines (a left title that the
    figures lift above a note with line breaks has its glyphs on its first line only)."""
    s = text.get_text()
    lines = s.count("\n") + 1
    kept = s.rstrip("\n").count("\n") + 1
    if kept == lines or text.get_rotation() != 0:
        return box
    return Bbox.from_extents(box.x0, box.y1 - box.height * kept / lines, box.x1, box.y1)


def _check_layout(fig):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    page = fig.bbox
    texts = _texts(fig)
    assert texts
    problems = []
    for text, box in texts:
        if box.x0 < page.x0 - 0.5 or box.x1 > page.x1 + 0.5 or box.y0 < page.y0 - 0.5 \
                or box.y1 > page.y1 + 0.5:
            problems.append(f"clipped: {text.get_text()!r} {box.bounds}")
    for i, (a, box_a) in enumerate(texts):
        for b, box_b in texts[i + 1:]:
            if box_a.width and box_b.width and _overlap(box_a, box_b) > 1.0:
                problems.append(f"overlap: {a.get_text()!r} and {b.get_text()!r}")
    for ax in fig.axes:
        area = ax.get_window_extent(renderer)
        own = list(ax.texts)  # notes drawn inside the panel on purpose
        if ax.get_legend() is not None:
            own += ax.get_legend().findobj(Text)
        for text, box in texts:
            if text not in own and _overlap(area, box) > 1.0:
                problems.append(f"over a panel: {text.get_text()!r}")
    assert not problems, "\n".join(problems[:10])


def _overlap(a, b) -> float:
    """Area [px^2] shared by two boxes."""
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return max(0.0, w) * max(0.0, h)


def test_case_figure_texts_fit_and_do_not_collide(runs):
    fig = plotting.case_figure(runs, case=2, title="Case 2, noise variant A: noise in the "
                               "position error only, as the paper's Figure 4")
    assert fig.get_layout_engine() is None  # placed by the fixed layout
    _check_layout(fig)


def test_zoom_figure_texts_fit_and_do_not_collide(runs):
    fig = plotting.zoom_figure(runs, [(0.5, 1.5), (2.0, 3.0)], window_names=("a", "b"),
                               title="a zoom with a title long enough to be wrapped onto a "
                                     "second line by the legend's title\n(second line)")
    _check_layout(fig)


def test_joint_figures_texts_fit_and_do_not_collide(runs):
    _check_layout(plotting.joint_overview_figure(runs, title="overview",
                                                 torque_limit=[50.0, 20.0],
                                                 events={"payload picked up": 1.5}))
    _check_layout(plotting.joint_zoom_figure(runs, {"before": (0.5, 1.4), "after": (1.6, 3.0)},
                                             title="zoom", events={"payload": 1.5}))


def test_wide_tick_labels_get_room(runs):
    # Large torques (five-digit tick labels) widen the left margin instead of running off.
    big = {name: _scaled(res, 1e4) for name, res in runs.items()}
    fig = plotting.case_figure(big, case=2, smooth=False)
    _check_layout(fig)
    narrow = plotting.case_figure(runs, case=2, smooth=False)
    left = min(ax.get_position().x0 for ax in fig.axes)
    assert left > min(ax.get_position().x0 for ax in narrow.axes)


def _scaled(res, factor):
    import dataclasses

    return dataclasses.replace(res, tau=np.asarray(res.tau) * factor)


def test_legend_hangs_below_the_top_edge_and_above_the_panels(runs):
    fig = plotting.zoom_figure(runs, [(0.5, 1.5)], title="t")
    fig.canvas.draw()
    legend = fig.legends[0].get_window_extent()
    top_panel = max(ax.get_window_extent().y1 for ax in fig.axes)
    assert legend.y1 <= fig.bbox.y1 - layout.LEGEND_TOP * fig.dpi + 1.0
    assert legend.y0 > top_panel
