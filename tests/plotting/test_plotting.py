"""Figures: panel layout, units, legends, readability rules, files and input checks; the
sweep and tuning figures; plotting as the only importer of matplotlib."""

import ast
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

import tdcontrol
from conftest import make_result, png_size
from tdcontrol import plotting
from tdcontrol.cases import paper
from tdcontrol.errors import ParameterError, ParameterTypeError, ShapeError
from tdcontrol.studies import tuning

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def grid():
    return np.arange(3001) * 1e-3


@pytest.fixture(scope="module")
def results(grid):
    t = grid
    e = np.column_stack([0.01 * np.exp(-t), 0.02 * np.exp(-2 * t)])
    K = np.column_stack([2 + 8 * np.abs(np.sin(t)), 2 + 3 * np.abs(np.sin(t))])
    return {"antsm": make_result(t, e, tau=np.column_stack([np.cos(t)] * 2), K_hat=K),
            "cntsm": make_result(t, 2 * e), "ntsm": make_result(t, 3 * e),
            "tdc": make_result(t, 1.5 * e)}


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


def test_no_adaptive_controller_no_gain_panel(grid):
    e = np.zeros((grid.size, 2))
    fig = plotting.case_figure({"tdc": make_result(grid, e)})
    assert len(fig.axes) == 8  # tracking, TDE, error, torque per joint; no K_hat panel
    assert fig.get_figheight() == pytest.approx(15.0 * 4 / 5)
    K = np.full_like(e, 2.0)
    assert len(plotting.case_figure({"antsm": make_result(grid, e, K_hat=K)}).axes) == 9


def notes(ax) -> list[str]:
    """A panel's notes: its right-hand title line and any text inside."""
    return [t.get_text() for t in ax.texts] + [ax.get_title(loc="right")]


def test_notes_sit_in_the_title_line_not_over_the_data(grid):
    e = np.column_stack([1e-3 * np.sin(5 * grid)] * 2)
    tau = np.column_stack([np.sin(grid)] * 2)
    tau[10] = 1000.0
    fig = plotting.case_figure({"antsm": make_result(grid, e, tau=tau)})
    ax = fig.axes[6]
    assert len(ax.texts) == 0  # nothing drawn inside the plot area
    assert ax.get_title(loc="right") == "peaks outside view: max 1000 N m"
    assert ax.get_title(loc="left") == "(g) joint 1: control torque $\\tau$\n"
    fig.canvas.draw()
    right = ax._right_title.get_window_extent()
    left = ax._left_title.get_window_extent()
    assert not right.overlaps(left)
    assert right.y0 >= ax.get_window_extent().y1  # above the plot area


def test_one_number_format_in_notes():
    assert [plotting.figures.fmt_number(x) for x in (-1004.6, 980.2, 12.345, 0.0123, 2e-5)] == [
        "-1005", "980", "12.3", "0.0123", "2.00e-05"]


def test_the_widest_curve_is_drawn_lowest(grid):
    e = np.zeros((grid.size, 2))
    wide = np.column_stack([50.0 * np.sin(40 * grid)] * 2)
    narrow = np.column_stack([np.sin(grid)] * 2)
    fig = plotting.case_figure({"antsm": make_result(grid, e, tau=wide),
                                "tdc": make_result(grid, e, tau=narrow)}, smooth=False)
    lines = {ln.get_color(): ln for ln in fig.axes[6].lines}
    red, purple = plotting.STYLE["antsm"]["color"], plotting.STYLE["tdc"]["color"]
    assert lines[red].get_zorder() < lines[purple].get_zorder()  # the proposed one below
    assert lines[red].get_alpha() < 1.0


def test_rare_spike_is_clipped_and_announced(grid):
    e = np.column_stack([1e-3 * np.sin(5 * grid)] * 2)
    tau = np.column_stack([np.sin(grid)] * 2)
    tau[10] = 500.0  # a start-up spike 500 times the signal
    fig = plotting.case_figure({"antsm": make_result(grid, e, tau=tau)})
    ax = fig.axes[6]
    lo, hi = ax.get_ylim()
    assert hi < 10.0
    assert any("outside view" in n and "max 500" in n for n in notes(ax))


def test_noise_dominated_torque_is_shown_as_a_band_of_moving_averages(grid):
    rng = np.random.default_rng(0)
    slow = np.column_stack([np.sin(2 * grid)] * 2)
    tau = slow + 100.0 * rng.standard_normal(slow.shape)
    e = np.zeros_like(slow)
    fig = plotting.case_figure({"antsm": make_result(grid, e, tau=tau)}, smooth_window=0.1)
    ax = fig.axes[6]
    # One line (the mean of the 100 ms moving average in each 0.1 s bin) over one band (its
    # 10-90 % quantiles there), not a solid block of raw samples.
    (line,) = ax.lines
    (band,) = ax.collections
    x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
    assert 30 <= x.size <= 40 and x[0] == grid[0] and x[-1] == grid[-1]
    assert np.std(y - np.sin(2 * x)) < 10.0  # averaged: far below the raw noise of 100
    assert band.get_zorder() < line.get_zorder()
    assert band.get_facecolor()[0][3] < 0.3  # light: the lines and the grid show through
    lo, hi = ax.get_ylim()
    assert hi - lo < 60.0  # fitted to the band, not to the raw samples (+-400)
    fmt = plotting.figures.fmt_number
    assert ax.get_title(loc="right").splitlines() == [
        "100 ms moving averages: mean (line) and 10-90 % band per 0.1 s",
        f"raw samples (noise-dominated, not drawn) span {fmt(tau[:, 0].min())} to "
        f"{fmt(tau[:, 0].max())} N m"]
    # The left title moves up above both lines of the note.
    assert ax.get_title(loc="left") == "(g) joint 1: control torque $\\tau$\n\n"
    raw = plotting.case_figure({"antsm": make_result(grid, e, tau=tau)}, smooth=False)
    np.testing.assert_array_equal(raw.axes[6].lines[0].get_ydata(), tau[:, 0])
    assert not raw.axes[6].collections


def test_a_line_that_would_be_a_solid_block_is_averaged(grid):
    # Noise as wide as the trend (the raw samples do not span four times the averages): still
    # a block of colour when drawn raw, so the panel shows the band.
    rng = np.random.default_rng(1)
    slow = np.column_stack([20.0 * np.sin(2 * grid)] * 2)
    tau = slow + 15.0 * rng.standard_normal(slow.shape)
    fig = plotting.case_figure({"antsm": make_result(grid, np.zeros_like(slow), tau=tau)})
    assert len(fig.axes[6].collections) == 1
    assert plotting.figures._solid_block([tau[:, 0]])
    assert not plotting.figures._solid_block([slow[:, 0]])


def test_envelope_bins_the_moving_average():
    t = np.arange(15001) * 1e-3
    avg = 1.0 + 0.1 * np.sign(np.sin(300 * t))
    x, mean, lo, hi, width = plotting.figures._envelope(t, avg, 0.1)
    assert width == pytest.approx(0.1)
    assert x[0] == 0.0 and x[-1] == 15.0 and np.all(np.diff(x) > 0)
    assert x.size == 151 + 1  # 150 full bins, the last sample's, and the first time
    assert np.all(lo <= mean) and np.all(mean <= hi)
    np.testing.assert_allclose((hi - lo)[:-2], 0.2, atol=1e-9)  # the last bin: one sample
    np.testing.assert_allclose(mean[:-2], 1.0, atol=0.02)
    # Long runs: at most 200 bins, each longer than the window.
    x, *_, width = plotting.figures._envelope(np.arange(60001) * 1e-3, np.zeros(60001), 0.1)
    assert width == pytest.approx(0.3) and x.size <= 203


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
    one = make_result(grid, np.zeros((grid.size, 1)))
    two = make_result(grid, np.zeros((grid.size, 2)))
    with pytest.raises(ParameterError, match="same number of joints"):
        plotting.case_figure({"a": one, "b": two})
    with pytest.raises(ParameterError, match="case_figure.smooth must be 'auto', True or False"):
        plotting.case_figure({"a": two}, smooth="yes")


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
    code = ("import sys; import tdcontrol, tdcontrol.studies.reproduce, tdcontrol.cases, "
            "tdcontrol.studies.report, tdcontrol.cli, tdcontrol.studies.sweep, "
            "tdcontrol.studies.tuning; "
            "before = 'matplotlib' in sys.modules; "
            "import tdcontrol.plotting; print(before, 'matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["False", "False"]


# -- only plotting imports matplotlib -------------------------------------------------------

PACKAGE = Path(tdcontrol.__file__).resolve().parent


def matplotlib_imports(path: Path) -> list[str]:
    """``file:line`` of every import of matplotlib in ``path``, at any depth (a lazy import
    inside a function counts), including ``importlib.import_module("matplotlib...")``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and getattr(node.func, "attr", getattr(node.func, "id", None))
              in ("import_module", "__import__")):
            names = [node.args[0].value]
        else:
            continue
        found += [f"{path.name}:{node.lineno}" for name in names
                  if name == "matplotlib" or name.startswith("matplotlib.")]
    return found


def test_the_import_scan_finds_matplotlib_wherever_it_is_imported(tmp_path):
    offender = tmp_path / "offender.py"
    offender.write_text("import os\n"
                        "def f():\n"
                        "    import matplotlib.pyplot as plt\n"
                        "    from matplotlib import colors\n"
                        "    import importlib\n"
                        "    return importlib.import_module('matplotlib.figure')\n"
                        "from . import plotting\n")
    assert matplotlib_imports(offender) == ["offender.py:3", "offender.py:4", "offender.py:6"]
    assert matplotlib_imports(PACKAGE / "plotting" / "figures.py")


def test_no_module_but_plotting_imports_matplotlib():
    modules = sorted(PACKAGE.rglob("*.py"))
    names = {p.relative_to(PACKAGE).as_posix() for p in modules}
    assert {"plotting/figures.py", "studies/sweep.py", "studies/tuning.py",
            "__init__.py"} <= names
    offenders = [hit for p in modules if p.parent != PACKAGE / "plotting"
                 for hit in matplotlib_imports(p)]
    assert offenders == []


# -- sweep and tuning figures ---------------------------------------------------------------

def lines_by_label(ax) -> dict:
    return {line.get_label(): line for line in ax.lines}


def xy(line):
    return np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float)


def test_metric_figure_draws_runs_medians_and_failed_runs():
    x = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0])
    y = np.array([1.0, 3.0, 8.0, 2.0, 6.0, np.nan, 4.0])
    fig = plotting.metric_figure(x, y, "eta", "rmse")
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_xlabel() == "eta"
    assert ax.get_ylabel() == "rmse [rad]"
    assert ax.get_title(loc="left") == "rmse against eta"
    lines = lines_by_label(ax)
    np.testing.assert_array_equal(xy(lines["runs"])[0], [1.0, 1.0, 1.0, 2.0, 2.0, 3.0])
    np.testing.assert_array_equal(xy(lines["runs"])[1], [1.0, 3.0, 8.0, 2.0, 6.0, 4.0])
    np.testing.assert_array_equal(xy(lines["median per value"])[0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(xy(lines["median per value"])[1], [3.0, 4.0, 4.0])
    # The failed run sits at the top of the finite values, at its parameter.
    bx, by = xy(lines["not ok (diverged / invalid)"])
    assert bx.tolist() == [3.0] and by.tolist() == [8.0]
    assert ax.get_xscale() == ax.get_yscale() == "linear"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == list(lines)


def test_metric_figure_uses_log_scales_for_wide_ranges_and_per_joint_units():
    fig = plotting.metric_figure([0.1, 1.0, 10.0], [1.0, 2.0, 3.0], "rho1", "iae_j2",
                                 title="my title", width=5.0, height=3.0, dpi=50)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
    assert ax.get_ylabel() == "iae_j2 [rad s]"
    assert ax.get_title(loc="left") == "my title"
    assert "not ok (diverged / invalid)" not in lines_by_label(ax)
    assert tuple(fig.get_size_inches()) == (5.0, 3.0) and fig.dpi == 50


def test_heatmap_figure_cell_means_hatches_and_labels():
    x = [1.0, 1.0, 2.0, 2.0, 1.0]
    y = [10.0, 20.0, 10.0, 20.0, 10.0]
    values = [1.0, 2.0, 3.0, np.nan, 5.0]
    fig = plotting.heatmap_figure(x, y, values, "eta", "K_max", "rmse")
    assert isinstance(fig, Figure) and len(fig.axes) == 2  # the map and its colour bar
    ax, bar = fig.axes
    (image,) = ax.images
    # Rows are y values, columns x values; the cell of (2, 20) holds only the failed run.
    np.testing.assert_array_equal(np.ma.filled(image.get_array(), np.nan),
                                  [[3.0, 3.0], [2.0, np.nan]])
    assert not isinstance(image.norm, LogNorm)
    hatched = [p for p in ax.patches if p.get_hatch() == "xx"]
    assert [tuple(p.get_xy()) for p in hatched] == [(0.5, 0.5)]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["1", "2"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["10", "20"]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("eta", "K_max")
    assert bar.get_ylabel() == "mean rmse [rad]"
    assert ax.get_title(loc="left") == "mean rmse over eta and K_max"
    assert tuple(fig.get_size_inches()) == pytest.approx((1.2 + 0.55 * 4, 1.2 + 0.45 * 4))


def test_heatmap_figure_bins_many_values_and_uses_a_log_scale_for_wide_means():
    rng = np.random.default_rng(1)
    x = rng.uniform(1.0, 100.0, 300)
    y = np.repeat([1.0, 2.0, 3.0], 100)
    values = np.exp(rng.uniform(0.0, 8.0, 300))
    fig = plotting.heatmap_figure(x, y, values, "a", "b", "ise", title="T")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert len(labels) == 12 and all("-" in text for text in labels)
    assert isinstance(ax.images[0].norm, LogNorm)
    assert not ax.patches
    assert fig.axes[1].get_ylabel() == "mean ise [rad^2 s]"
    assert ax.get_title(loc="left") == "T"
    assert ax.images[0].get_array().shape == (3, 12)


def remark1_step(**changes):
    fields = dict(step=1, parameter="M_bar", controller="cntsm", held={},
                  values=(0.01, 0.05, 0.2, 1.0, 2.0), rule="best", rows=(),
                  objective=(0.3, 0.1, 0.12, 0.5, math.nan),
                  chatter=(10.0, 12.0, 15.0, 40.0, math.nan), scanned=3, chosen_index=1,
                  chosen=0.05, chatter_reference=10.0)
    fields.update(changes)
    return tuning.StepSweep(**fields)


def test_tuning_step_figure_shows_objective_chatter_choice_and_thresholds():
    fig = plotting.tuning_step_figure(remark1_step(), "rmse", degrade=0.1, chatter=2.0)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    ax, tv_ax = fig.axes
    assert ax.get_xlabel() == "M_bar" and ax.get_ylabel() == "rmse [rad]"
    assert tv_ax.get_ylabel() == "torque total variation [N m]"
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log" and tv_ax.get_yscale() == "log"
    assert ax.get_title(loc="left") == "Remark 1, step 1: M_bar (cntsm, rule best); 1 diverged"
    lines = lines_by_label(ax)
    np.testing.assert_array_equal(xy(lines["rmse"])[0], [0.01, 0.05, 0.2])
    np.testing.assert_array_equal(xy(lines["rmse, beyond the scan"])[1], [0.5])
    assert set(xy(lines["chosen 0.05"])[0]) == {0.05}
    # 10 % over the best scanned objective (0.1).
    assert xy(lines["degrades: +10 % over the best"])[1] == pytest.approx([0.11, 0.11])
    diverged = [ln for label, ln in lines.items() if label.startswith("_")]
    assert [set(xy(ln)[0]) for ln in diverged] == [{2.0}]
    tv = lines_by_label(tv_ax)
    np.testing.assert_array_equal(xy(tv["torque total variation"])[1], [10.0, 12.0, 15.0, 40.0])
    assert set(xy(tv["chatters: 2 x the reference"])[1]) == {20.0}
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == [label for label in list(lines) + list(tv) if not label.startswith("_")]


def test_tuning_step_figure_chatter_rule_has_no_degradation_level():
    step = remark1_step(rule="chatter", values=(1.0, 2.0, 3.0), objective=(-1.0, 0.2, 0.3),
                        chatter=(1.0, 2.0, 3.0), scanned=3, chatter_reference=math.nan)
    fig = plotting.tuning_step_figure(step, "iae", degrade=0.2, chatter=3.0)
    ax, tv_ax = fig.axes
    assert not any(label.startswith("degrades") for label in lines_by_label(ax))
    assert not any(label.startswith("chatters") for label in lines_by_label(tv_ax))
    assert ax.get_xscale() == ax.get_yscale() == "linear"  # a ratio of 3, a negative value
    assert ax.get_title(loc="left").endswith("(cntsm, rule chatter)")


def test_tuning_step_figure_rejects_what_is_not_a_step():
    with pytest.raises(ParameterTypeError) as info:
        plotting.tuning_step_figure(SimpleNamespace(step=1), "rmse", degrade=0.1, chatter=2.0)
    assert str(info.value) == ("tuning_step_figure.step must be a tuning.StepSweep, got "
                               "SimpleNamespace without 'parameter'")
    with pytest.raises(ShapeError) as info:
        plotting.tuning_step_figure(remark1_step(objective=(0.1, 0.2)), "rmse", degrade=0.1,
                                    chatter=2.0)
    assert str(info.value) == ("tuning_step_figure.step.objective: expected shape (5,), got "
                               "shape (2,)")
    with pytest.raises(ParameterError) as info:
        plotting.tuning_step_figure(remark1_step(), "rmse", degrade=-0.1, chatter=2.0)
    assert str(info.value) == "tuning_step_figure.degrade must be >= 0, got -0.1"


def test_optuna_history_figure_best_so_far_skips_infeasible_and_diverged_trials():
    numbers = [3, 0, 1, 2, 4]  # out of order, as a study may list them
    J = [0.5, 1.0, 0.8, math.inf, 0.6]
    tv = [90.0, 10.0, 20.0, 30.0, 40.0]
    fig = plotting.optuna_history_figure(numbers, J, start=1.0, best=0.6, best_number=4,
                                         study_name="s", tv=tv, max_tv=50.0)
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    lines = lines_by_label(ax)
    assert xy(lines["trial"])[0].tolist() == [0.0, 1.0, 4.0]
    assert xy(lines["trial"])[1].tolist() == [1.0, 0.8, 0.6]
    hollow = lines["torque TV above 50 N m"]
    assert xy(hollow)[0].tolist() == [3.0] and hollow.get_markerfacecolor() == "none"
    assert xy(lines["best so far"])[1].tolist() == [1.0, 0.8, 0.8, 0.8, 0.6]
    assert set(xy(lines["paper's parameters 1"])[1]) == {1.0}
    assert xy(lines["diverged on a draw"])[0].tolist() == [2.0]
    assert xy(lines["diverged on a draw"])[1].tolist() == [1.0]
    assert ax.get_yscale() == "log"
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("trial", "robust objective J [rad]")
    assert ax.get_title(loc="left") == "Optuna study s: best 0.6 (trial 4)"
    # Without a ceiling every finished trial counts.
    free = lines_by_label(plotting.optuna_history_figure(
        numbers, J, start=1.0, best=0.5, best_number=3, study_name="s").axes[0])
    assert xy(free["best so far"])[1].tolist() == [1.0, 0.8, 0.8, 0.5, 0.5]
    assert not any(label.startswith("torque TV") for label in free)
    # A baseline's study starts from its default gains, and says so.
    named = lines_by_label(plotting.optuna_history_figure(
        numbers, J, start=1.0, best=0.5, best_number=3, study_name="s",
        start_label="default gains").axes[0])
    assert set(xy(named["default gains 1"])[1]) == {1.0}
    assert not any(label.startswith("paper's") for label in named)


def test_optuna_history_figure_needs_tv_with_a_ceiling():
    with pytest.raises(ParameterError) as info:
        plotting.optuna_history_figure([0], [1.0], start=1.0, best=1.0, best_number=0,
                                       study_name="s", max_tv=5.0)
    assert str(info.value) == "optuna_history_figure.tv must be given with max_tv, got None"
    with pytest.raises(ShapeError, match=r"optuna_history_figure.J: expected shape \(2,\)"):
        plotting.optuna_history_figure([0, 1], [1.0], start=1.0, best=1.0, best_number=0,
                                       study_name="s")


def test_pareto_figure_joins_the_front_in_order_of_torque_variation():
    J = [1.0, 0.5, 0.8, 0.3, math.inf]
    tv = [10.0, 30.0, 5.0, 60.0, 1.0]
    on = [False, True, True, True, False]
    fig = plotting.pareto_figure(J, tv, on, start=(1.0, 10.0), study_name="mo")
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    lines = lines_by_label(ax)
    assert xy(lines["trial"])[0].tolist() == [10.0] and xy(lines["trial"])[1].tolist() == [1.0]
    assert xy(lines["Pareto front"])[0].tolist() == [5.0, 30.0, 60.0]
    assert xy(lines["Pareto front"])[1].tolist() == [0.8, 0.5, 0.3]
    assert xy(lines["paper's parameters"])[0].tolist() == [10.0]
    assert xy(lines["paper's parameters"])[1].tolist() == [1.0]
    named = lines_by_label(plotting.pareto_figure(J, tv, on, start=(1.0, 10.0), study_name="mo",
                                                  start_label="scenario's gains").axes[0])
    assert xy(named["scenario's gains"])[0].tolist() == [10.0]
    assert ax.get_xscale() == ax.get_yscale() == "log"
    assert ax.get_xlabel() == "mean torque total variation [N m]"
    assert ax.get_ylabel() == "robust objective J [rad]"
    assert ax.get_title(loc="left") == "Optuna study mo: 3 trials on the Pareto front"
    flat = plotting.pareto_figure([0.0, 1.0], [1.0, 2.0], [True, True], start=(1.0, 2.0),
                                  study_name="mo")
    assert flat.axes[0].get_xscale() == "linear"  # a zero objective: no log axes


def test_sweep_figures_reject_mismatched_and_non_numeric_input():
    with pytest.raises(ShapeError) as info:
        plotting.metric_figure([1.0, 2.0], [1.0], "eta", "rmse")
    assert str(info.value) == "metric_figure.y: expected shape (2,), got shape (1,)"
    with pytest.raises(ShapeError, match=r"heatmap_figure.values: expected shape \(2,\)"):
        plotting.heatmap_figure([1.0, 2.0], [1.0, 2.0], [1.0], "a", "b", "rmse")
    with pytest.raises(ParameterTypeError) as info:
        plotting.metric_figure([1.0], [1.0], "eta", 3)
    assert str(info.value) == "metric_figure.metric must be a string, got 3"
    with pytest.raises(ParameterTypeError, match="pareto_figure.J must be an array of real"):
        plotting.pareto_figure(["x"], [1.0], [True], start=(1.0, 1.0), study_name="mo")


def test_panel_letters_go_on_after_z():
    import itertools

    letters = list(itertools.islice(plotting.figures._panel_letters(), 29))
    assert letters[:3] == ["a", "b", "c"] and letters[25:] == ["z", "aa", "ab", "ac"]


def test_case_figure_of_more_than_two_joints_has_a_row_per_joint(grid):
    # Seven joints: not the two-link layout stretched to seven columns but a row per joint,
    # tracking, error, torque, TDE error and the adaptive gain in a panel of its own.
    e = 1e-3 * np.column_stack([np.sin(grid + j) for j in range(7)])
    K = np.full_like(e, 2.0)
    res = make_result(grid, e, K_hat=K, h_gap=1e-2 * np.cos(np.column_stack([grid] * 7)))
    res.settings["controller"]["tau_max"] = [87.0] * 4 + [12.0] * 3
    fig = plotting.case_figure({"antsm": res}, case=None, title="seven")
    assert len(fig.axes) == 7 * 5
    heads = [ax.get_title(loc="left").rstrip("\n") for ax in fig.axes[:5]]
    assert heads == ["tracking: $q$ and reference $q_d$", "tracking error $e = q_d - q$",
                     "control torque $\\tau$", "TDE error $h - \\hat h$",
                     "adaptive gain $\\hat K$, eq. (10)"]
    assert [fig.axes[5 * j].get_ylabel().splitlines()[0] for j in range(7)] == [
        f"joint {j + 1}" for j in range(7)]
    # The tracking panel: the reference (dashed black) and the run.
    assert [ln.get_label() for ln in fig.axes[0].lines] == [
        "reference $q_d$", plotting.STYLE["antsm"]["label"]]
    # The controller's tau_max is the torque limit: 12 N m on joint 5, far from its torque.
    assert "limit ±12 N m not in view (peak 0%)" in fig.axes[5 * 4 + 2].get_title(
        loc="right").splitlines()
    assert fig.get_figwidth() == pytest.approx(1.2 + 3.2 * 5)
    assert fig.get_figheight() == pytest.approx(1.0 + 1.75 * 7)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[:2] == ["reference $q_d$", plotting.STYLE["antsm"]["label"]]
    zoom = plotting.zoom_figure({"antsm": res}, [(0.5, 1.0), (2.0, 3.0)],
                                window_names=("early", "late"))
    assert len(zoom.axes) == 7 * 2  # a row per joint, a column per window
    assert zoom.axes[0].get_title(loc="left") == "early: $t \\in [0.5, 1]$ s"


def _named(res, names, how="repr"):
    n = len(names)
    if how == "repr":
        res.settings["plant"] = {"name": "MujocoPlant", "repr": (
            f"MujocoPlant('arm', n={n}, integrator='RK4', payload_mass=0, "
            f"joints={list(names)!r} (all), locked=['finger'])")}
    else:
        res.settings["plant"] = {"name": "MujocoPlant", "joint_names": list(names)}
    return res


@pytest.mark.parametrize("how", ["repr", "settings"])
def test_joint_names_come_from_the_runs_settings(grid, how):
    names = ("shoulder_pan", "shoulder_lift", "elbow")
    res = _named(make_result(grid, np.zeros((grid.size, 3))), names, how)
    fig = plotting.joint_overview_figure({"tdc": res}, tracking=True)
    assert len(fig.axes) == 3 * 4  # tracking, error, torque, TDE error
    assert [fig.axes[4 * j].get_ylabel().splitlines()[0] for j in range(3)] == list(names)
    zoom = plotting.joint_zoom_figure({"tdc": res}, [(0.5, 1.0)])
    assert zoom.axes[2].get_ylabel() == "elbow\n$e_3$ [deg]"


def test_joint_names_of_a_plant_or_given_and_two_joint_titles(grid):
    plant = SimpleNamespace(joint_names=("hip", "knee"))
    res = make_result(grid, np.zeros((grid.size, 2)))
    fig = plotting.case_figure({"tdc": res}, joint_names=plant)
    assert fig.axes[0].get_title(loc="left") == "(a) hip: tracking"
    assert fig.axes[1].get_title(loc="left") == "(b) knee: tracking"
    zoom = plotting.zoom_figure({"tdc": res}, [(0.5, 1.0)], joint_names=["a", "b"])
    assert zoom.axes[1].get_title(loc="left").startswith("(b) b: error")
    # Without names anywhere: joint 1, joint 2 (the paper's figures).
    assert plotting.case_figure({"tdc": res}).axes[0].get_title(
        loc="left") == "(a) joint 1: tracking"
    with pytest.raises(ParameterError, match="case_figure.joint_names must be 2 non-empty "
                                             "names"):
        plotting.case_figure({"tdc": res}, joint_names=["only one"])


def test_joint_subscripts_beyond_nine_are_grouped(grid):
    fig = plotting.joint_overview_figure({"tdc": make_result(grid, np.zeros((grid.size, 12)))})
    assert fig.axes[3 * 11].get_ylabel() == "joint 12\n$e_{12}$ [deg]"
    assert fig.axes[3 * 8].get_ylabel() == "joint 9\n$e_9$ [deg]"
