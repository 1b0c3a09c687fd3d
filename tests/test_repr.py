"""Compact reprs of results, batches, controllers and plants; Result.to_pandas and plot."""

from __future__ import annotations

import builtins

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import _repr
from tdcontrol.errors import MissingDependency


@pytest.fixture(scope="module")
def short_run():
    return tc.paper.run(1, "antsm", duration=0.5)


def test_value_collapses_equal_joints_and_shortens_long_vectors():
    assert _repr.value([0.05, 0.05]) == "0.05"
    assert _repr.value([1.0, 2.0]) == "[1, 2]"
    assert _repr.value(np.arange(7.0)) == "[0, 1, 2, 3, ... (7 values)]"
    assert _repr.value(np.diag([1.0, 2.0])) == "diag[1, 2]"
    assert _repr.value(None) == "None" and _repr.value("sat") == "'sat'"


def test_result_repr_is_a_few_lines_with_status_and_rmse(short_run):
    text = repr(short_run)
    lines = text.splitlines()
    assert 2 <= len(lines) <= 4
    assert lines[0] == "Result(antsm, n=2, 501 samples, 0.5 s, status='ok')"
    rmse = np.sqrt(np.mean(short_run.error**2, axis=0))
    assert f"RMSE [rad]: {_repr.value(rmse)}" in text
    assert "case=1" in text


def test_batch_repr_is_short_and_counts_runs():
    mc = tc.paper.monte_carlo(1, "antsm", 3, seed=0, duration=0.3)
    text = repr(mc)
    assert len(text) < 1000
    assert text.startswith("BatchResult(3 runs x 2 joints, 301 samples, 3 ok, 0 diverged")
    assert f"max {_repr.value(mc.rmse.max(0))}" in text


def test_controller_and_plant_reprs_collapse_uniform_gains():
    text = repr(tc.ANTSM(7, M_bar=[0.5, 0.5, 0.3, 0.3, 0.1, 0.1, 0.05]))
    assert text.startswith("ANTSM(k=1, a=1.2, rho1=2,")
    assert "M_bar=[0.5, 0.5, 0.3, 0.3, ... (7 values)]" in text
    assert len(text.splitlines()) <= 4
    assert repr(tc.TwoLinkArm()) == (
        "TwoLinkArm(l1=1, l2=0.8, m1=1, m2=1, g=9.8, Fv=5, Fc=5, payload=0)")


def test_to_pandas_is_long_and_matches_the_arrays(short_run):
    df = short_run.to_pandas()
    assert list(df.columns) == ["time", "joint", "signal", "value"]
    assert len(df) == (len(tc.simulation.SERIES) - 1) * short_run.t.size * 2
    tau2 = df[(df.signal == "tau") & (df.joint == 2)]
    np.testing.assert_array_equal(tau2.time.to_numpy(), short_run.t)
    np.testing.assert_array_equal(tau2.value.to_numpy(), short_run.tau[:, 1])


def test_to_pandas_without_pandas_names_the_extra(short_run, monkeypatch):
    real_import = builtins.__import__

    def no_pandas(name, *args, **kwargs):
        if name == "pandas":
            raise ImportError("no pandas")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pandas)
    with pytest.raises(MissingDependency,
                       match=r"Result.to_pandas needs pandas: pip install 'tdcontrol\[pandas\]'"):
        short_run.to_pandas()


def test_plot_draws_one_row_per_joint_and_only_present_panels(short_run):
    fig = short_run.plot(tracking=False)
    # error, torque, TDE error and K_hat for an adaptive TDE controller: 4 columns x 2 joints
    assert len(fig.axes) == 8
    assert fig.axes[0].lines[0].get_ydata()[-1] == pytest.approx(
        np.rad2deg(short_run.error[-1, 0]))
    assert len(short_run.plot().axes) == 8 + 2  # by default a tracking panel per joint too
    tdc = tc.paper.run(1, "tdc", duration=0.5)
    assert len(tdc.plot(tracking=False).axes) == 6  # no K_hat column without adaptation
