"""Figures: panel layout, units, legends, readability rules, files and input checks."""

import struct
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

from tdcontrol import paper, plotting
from tdcontrol.errors import ParameterError, ParameterTypeError


def fake_result(t, error, tau=None, K_hat=None, h_gap=None, K_bounds=(2.0, 10.0)):
    """A Result-like object with the arrays the figures read."""
    n = error.shape[1]
    q_d = np.column_stack([np.sin(t)] * n)
    return SimpleNamespace(
        t=t, q=q_d - error, q_d=q_d, error=error,
        tau=np.zeros_like(error) if tau is None else tau,
        h=np.zeros_like(error) if h_gap is None else h_gap,
        h_hat=np.zeros_like(error),
        K_hat=np.full_like(error, np.nan) if K_hat is None else K_hat,
        settings={"controller": {"K_min": [K_bounds[0]] * n, "K_max": [K_bounds[1]] * n}})


@pytest.fixture(scope="module")
def grid():
    return np.arange(3001) * 1e-3


@pytest.fixture(scope="module")
def results(grid):
    t = grid
    e = np.column_stack([0.01 * np.exp(-t), 0.02 * np.exp(-2 * t)])
    K = np.column_stack([2 + 8 * np.abs(np.sin(t)), 2 + 3 * np.abs(np.sin(t))])
    return {"antsm": fake_result(t, e, tau=np.column_stack([np.cos(t)] * 2), K_hat=K),
            "cntsm": fake_result(t, 2 * e), "ntsm": fake_result(t, 3 * e),
            "tdc": fake_result(t, 1.5 * e)}


def titles(fig):
    return [ax.get_title(loc="left") for ax in fig.axes]


def test_case_figure_has_the_nine_panels_of_the_paper(results):
    fig = plotting.case_figure(results, case=1)
    assert isinstance(fig, Figure)
    heads = titles(fig)
    assert len(heads) == 9
    assert [h[:3] for h in heads] == [f"({c})" for c in "abcdefghi"]
    assert "joint 1: tracking" in heads[0] and "joint 2: tracking" in heads[1]
    assert "TDE error" in heads[2] and "TDE error" in heads[3]
    assert "tracking error" in heads[4] and "control torque" in heads[7]
    assert "adaptive gain" in heads[8]
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "[deg]" in labels[0] and "[deg]" in labels[4]
    assert "[N m]" in labels[2] and "[N m]" in labels[6]
    assert fig.axes[-1].get_xlabel() == "time $t$ [s]"


def test_case_figure_overlays_every_controller_with_the_reference_in_degrees(results):
    fig = plotting.case_figure(results, case=1)
    ax = fig.axes[0]
    assert len(ax.lines) == 1 + len(results)
    ref = ax.lines[0]
    np.testing.assert_allclose(ref.get_ydata(), np.rad2deg(results["antsm"].q_d[:, 0]))
    err_lines = {line.get_label(): line for line in fig.axes[4].lines}
    antsm = err_lines[plotting.STYLE["antsm"]["label"]]
    np.testing.assert_allclose(antsm.get_ydata(), np.rad2deg(results["antsm"].error[:, 0]))


def test_legend_names_reference_then_proposed_controller_first(results):
    fig = plotting.case_figure(results, title="my title")
    legend = fig.legends[0]
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts[0] == "reference $q_d$"
    assert texts[1] == plotting.STYLE["antsm"]["label"]
    assert set(texts[1:]) == {plotting.STYLE[c]["label"] for c in results}
    assert legend.get_title().get_text() == "my title"


def test_gain_panel_draws_adaptive_gains_and_their_bounds(results):
    fig = plotting.case_figure(results)
    ax = fig.axes[8]
    gains = [line for line in ax.lines if "joint" in line.get_label()]
    assert len(gains) == 2  # only antsm adapts, one line per joint
    levels = sorted({line.get_ydata()[0] for line in ax.lines if line not in gains})
    assert levels == [2.0, 10.0]
    lo, hi = ax.get_ylim()
    assert lo < 2.0 and hi > 10.0


def test_no_adaptive_controller_leaves_a_note_instead_of_gain_lines(grid):
    e = np.zeros((grid.size, 2))
    fig = plotting.case_figure({"tdc": fake_result(grid, e)})
    ax = fig.axes[8]
    assert not ax.lines
    assert any("no adaptive gain" in t.get_text() for t in ax.texts)


def test_rare_spike_is_clipped_and_announced(grid):
    e = np.column_stack([1e-3 * np.sin(5 * grid)] * 2)
    tau = np.column_stack([np.sin(grid)] * 2)
    tau[10] = 500.0  # a start-up spike 500 times the signal
    fig = plotting.case_figure({"antsm": fake_result(grid, e, tau=tau)})
    ax = fig.axes[6]
    lo, hi = ax.get_ylim()
    assert hi < 10.0
    notes = [t.get_text() for t in ax.texts]
    assert any("outside view" in n and "max 500" in n for n in notes)


def test_noise_dominated_torque_is_shown_as_moving_average(grid):
    rng = np.random.default_rng(0)
    slow = np.column_stack([np.sin(2 * grid)] * 2)
    tau = slow + 100.0 * rng.standard_normal(slow.shape)
    e = np.zeros_like(slow)
    fig = plotting.case_figure({"antsm": fake_result(grid, e, tau=tau)}, smooth_window=0.1)
    ax = fig.axes[6]
    (line,) = ax.lines
    y = np.asarray(line.get_ydata())
    assert np.std(y - slow[:, 0]) < 20.0  # averaged: far below the raw noise of 100
    assert any("moving averages" in t.get_text() for t in ax.texts)
    raw = plotting.case_figure({"antsm": fake_result(grid, e, tau=tau)}, smooth=False)
    np.testing.assert_array_equal(raw.axes[6].lines[0].get_ydata(), tau[:, 0])


def test_zoom_figure_rows_are_the_windows_and_columns_the_joints(results):
    windows = ((0.2, 0.8), (1.0, 1.5), (2.0, 2.9))
    fig = plotting.zoom_figure(results, windows, window_names=("a", "b", "c"))
    assert len(fig.axes) == 6
    for r, (t0, t1) in enumerate(windows):
        for j in range(2):
            ax = fig.axes[2 * r + j]
            assert ax.get_xlim() == pytest.approx((t0, t1))
            assert f"joint {j + 1}" in ax.get_title(loc="left")
            curves = [ln for ln in ax.lines if not ln.get_label().startswith("_")]
            assert len(curves) == len(results)
            for line in curves:
                x = np.asarray(line.get_xdata())
                assert x.min() >= t0 - 1e-9 and x.max() <= t1 + 1e-9


def test_zoom_figure_accepts_the_paper_windows(results):
    fig = plotting.zoom_figure(results, {"first": (0.5, 1.0)})
    assert "(first)" in fig.axes[0].get_title(loc="left")
    assert len(paper.WINDOWS[1]) == 3


@pytest.mark.parametrize("windows, exc, text", [
    ([], ParameterError, "zoom_figure.windows must hold at least one window, got none"),
    ([(2.0, 1.0)], ParameterError, "zoom_figure.windows[0] must be (t0, t1) with t0 < t1"),
    ([(50.0, 60.0)], ParameterError, "zoom_figure.windows[0] = (50, 60) s selects no sample"),
    ("1-3", ParameterTypeError, "zoom_figure.windows must be a sequence of (t0, t1) pairs"),
])
def test_zoom_figure_rejects_bad_windows(results, windows, exc, text):
    with pytest.raises(exc) as info:
        plotting.zoom_figure(results, windows)
    assert str(info.value).startswith(text)


def test_bad_results_are_rejected_with_clear_messages(grid):
    with pytest.raises(ParameterTypeError, match="case_figure.results must be a non-empty "
                                                 "mapping name -> Result, got an empty mapping"):
        plotting.case_figure({})
    with pytest.raises(ParameterTypeError, match=r"results\['x'\] must be a Result, got "
                                             "SimpleNamespace without 'q'"):
        plotting.case_figure({"x": SimpleNamespace(t=grid)})
    one = fake_result(grid, np.zeros((grid.size, 1)))
    two = fake_result(grid, np.zeros((grid.size, 2)))
    with pytest.raises(ParameterError, match="same number of joints"):
        plotting.case_figure({"a": one, "b": two})
    with pytest.raises(ParameterError, match="case_figure.smooth must be 'auto', True or False"):
        plotting.case_figure({"a": two}, smooth="yes")


def png_size(data: bytes):
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_save_figure_writes_each_format(results, tmp_path):
    fig = plotting.zoom_figure(results, [(0.0, 1.0)], dpi=50, width=4.0, height=3.0)
    paths = plotting.save_figure(fig, tmp_path / "sub" / "zoom.whatever", ("png", "pdf", "svg"))
    assert [p.name for p in paths] == ["zoom.png", "zoom.pdf", "zoom.svg"]
    assert png_size(paths[0].read_bytes()) == (200, 150)
    assert paths[1].read_bytes()[:5] == b"%PDF-"
    assert b"<svg" in paths[2].read_bytes()[:2000]
    assert png_size(plotting.png_bytes(fig)) == (200, 150)
    with pytest.raises(ParameterError, match="save_figure.formats must be one of"):
        plotting.save_figure(fig, tmp_path / "x", ("jpg",))


def test_pdf_output_is_reproducible(results, tmp_path):
    fig = plotting.zoom_figure(results, [(0.0, 1.0)], dpi=50, width=4.0, height=3.0)
    a = plotting.save_figure(fig, tmp_path / "a", ("pdf",))[0].read_bytes()
    b = plotting.save_figure(fig, tmp_path / "b", ("pdf",))[0].read_bytes()
    assert a == b


def test_plotting_never_touches_pyplot_and_is_the_only_matplotlib_importer():
    code = ("import sys; import tdcontrol, tdcontrol.study, tdcontrol.config, "
            "tdcontrol.report, tdcontrol.cli; before = 'matplotlib' in sys.modules; "
            "import tdcontrol.plotting; print(before, 'matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["False", "False"]
