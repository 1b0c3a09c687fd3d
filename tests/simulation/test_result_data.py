"""Result as data: the wide data frame (time-indexed, a column per signal and joint, units in
``df.attrs``) beside the long one, and Result.plot's tracking panels."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.simulation.result import SERIES, UNITS

pd = pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def run():
    return tc.paper.run(1, "antsm", duration=0.3)


def test_wide_frame_is_time_indexed_with_a_column_per_signal_and_joint(run):
    df = run.to_pandas(wide=True)
    assert df.index.name == "time" and df.shape == (run.t.size, (len(SERIES) - 1) * run.n)
    np.testing.assert_array_equal(df.index.to_numpy(), run.t)
    assert df.columns.names == ["signal", "joint"]
    assert list(df.columns.get_level_values("signal").unique()) == list(SERIES[1:])
    np.testing.assert_array_equal(df["tau", 2].to_numpy(), run.tau[:, 1])
    assert list(df["q"].columns) == [1, 2]
    np.testing.assert_array_equal(df["q"].to_numpy(), run.q)


def test_wide_and_long_frames_hold_the_same_values_and_units(run):
    wide, long = run.to_pandas(wide=True), run.to_pandas()
    assert list(long.columns) == ["time", "joint", "signal", "value"]  # the default unchanged
    pivot = long.pivot_table(index="time", columns=["signal", "joint"], values="value",
                             observed=True, dropna=False)
    for name in ("q", "error", "K_hat"):
        np.testing.assert_array_equal(pivot[name].to_numpy(), wide[name].to_numpy())
    assert wide.attrs["units"] == long.attrs["units"]
    assert wide.attrs["units"]["time"] == "s" and wide.attrs["units"]["tau"] == "N m"
    assert wide.attrs["units"]["q"] == UNITS["q"] == "rad"


def test_wide_frame_of_a_task_space_run_adds_the_end_effector(run):
    x = np.tile([0.5, 0.1, 0.0], (run.t.size, 1))
    res = dataclasses.replace(run, x=x, x_d=x + 0.01)
    df = res.to_pandas(wide=True)
    assert list(df["x"].columns) == [1, 2, 3] and df.attrs["units"]["x"] == "m"
    np.testing.assert_array_equal(df["x_d"].to_numpy(), x + 0.01)
    assert "x" not in res.to_pandas().signal.cat.categories  # the long form: joints only


def test_plot_draws_q_against_q_d_first(run):
    pytest.importorskip("matplotlib")
    fig = run.plot()
    ax = fig.axes[0]
    ys = [np.asarray(line.get_ydata(), dtype=float) for line in ax.lines]
    q1, qd1 = np.rad2deg(run.q[:, 0]), np.rad2deg(run.q_d[:, 0])
    assert any(y.shape == q1.shape and np.allclose(y, q1) for y in ys)
    assert any(y.shape == qd1.shape and np.allclose(y, qd1) for y in ys)
    # and it can be left out
    assert len(run.plot(tracking=False).axes) == len(fig.axes) - run.n
