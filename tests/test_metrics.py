"""Tests of tdcontrol.metrics against hand-computed values on small synthetic results."""

from __future__ import annotations

import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tdcontrol.errors import ParameterError, ParameterTypeError, ShapeError
from tdcontrol.metrics import (
    METRICS,
    K_hat_max,
    K_hat_mean,
    combine_joints,
    iae,
    ise,
    itae,
    lyapunov_gain,
    lyapunov_ratio_max,
    lyapunov_share,
    max_abs_error,
    rms_torque,
    rmse,
    summary,
    tde_delta,
    tde_error_rms,
    tde_inverse,
    torque_total_variation,
)

NAN = math.nan


def small_result() -> SimpleNamespace:
    """Five samples, dt = 0.5 s, two joints. Joint 2 has no TDE and no adaptive gain."""
    return SimpleNamespace(
        t=np.array([0.0, 0.5, 1.0, 1.5, 2.0]),
        error=np.array([[1.0, 0.0], [-1.0, 0.0], [2.0, 0.0], [0.0, 0.0], [-2.0, 3.0]]),
        tau=np.array([[0.0, 2.0], [1.0, 2.0], [-1.0, 2.0], [1.0, 2.0], [0.0, 2.0]]),
        h=np.ones((5, 2)),
        h_hat=np.array([[NAN, NAN], [1.0, NAN], [0.0, NAN], [1.0, NAN], [3.0, NAN]]),
        K_hat=np.array([[NAN, NAN], [1.0, NAN], [2.0, NAN], [3.0, NAN], [4.0, NAN]]),
    )


def uniform_result(n_samples=1001, dt=0.01, n=2, seed=0) -> SimpleNamespace:
    rng = np.random.default_rng(seed)
    shape = (n_samples, n)
    return SimpleNamespace(t=np.arange(n_samples) * dt, error=rng.normal(size=shape),
                           tau=rng.normal(size=shape), h=rng.normal(size=shape),
                           h_hat=rng.normal(size=shape), K_hat=rng.uniform(size=shape))


# --- Hand-computed values --------------------------------------------------------------------

def test_error_metrics_by_hand():
    r = small_result()
    np.testing.assert_allclose(rmse(r), [math.sqrt(10 / 5), math.sqrt(9 / 5)], rtol=1e-15)
    np.testing.assert_array_equal(max_abs_error(r), [2.0, 3.0])
    # Rectangle rule, every sample weighted by dt = 0.5 s.
    np.testing.assert_allclose(iae(r), [0.5 * 6, 0.5 * 3], rtol=1e-15)
    np.testing.assert_allclose(ise(r), [0.5 * 10, 0.5 * 9], rtol=1e-15)
    # sum t_k |e_k| dt: 0.5 * (0*1 + 0.5*1 + 1*2 + 1.5*0 + 2*2), and 0.5 * (2*3).
    np.testing.assert_allclose(itae(r), [0.5 * 6.5, 0.5 * 6.0], rtol=1e-15)


def test_torque_metrics_by_hand():
    r = small_result()
    np.testing.assert_allclose(rms_torque(r), [math.sqrt(3 / 5), 2.0], rtol=1e-15)
    np.testing.assert_array_equal(torque_total_variation(r), [1 + 2 + 2 + 1, 0.0])


def test_tde_and_adaptive_gain_metrics_by_hand():
    r = small_result()
    tde = tde_error_rms(r)
    # h - h_hat = [nan, 0, 1, 0, -2]: the NaN sample (delay line not yet filled) is skipped.
    assert tde[0] == pytest.approx(math.sqrt(5 / 4), rel=1e-15)
    assert math.isnan(tde[1])
    mean, peak = K_hat_mean(r), K_hat_max(r)
    assert mean[0] == 2.5 and peak[0] == 4.0
    assert math.isnan(mean[1]) and math.isnan(peak[1])


def test_metrics_return_float_arrays_per_joint():
    r = uniform_result(n=7)
    for metric in (rmse, max_abs_error, iae, ise, itae, rms_torque, torque_total_variation,
                   tde_error_rms, K_hat_mean, K_hat_max):
        out = metric(r)
        assert isinstance(out, np.ndarray)
        assert out.shape == (7,) and out.dtype == np.float64


def test_integrals_on_a_nonuniform_grid():
    # dt_k = [1, 2, 2]: the last sample reuses the period before it.
    r = SimpleNamespace(t=np.array([0.0, 1.0, 3.0]), error=np.array([[1.0], [2.0], [-1.0]]))
    np.testing.assert_allclose(iae(r), [1 * 1 + 2 * 2 + 1 * 2])
    np.testing.assert_allclose(ise(r), [1 * 1 + 4 * 2 + 1 * 2])
    np.testing.assert_allclose(itae(r), [0 * 1 * 1 + 1 * 2 * 2 + 3 * 1 * 2])


def test_constant_error_integrates_to_error_times_duration():
    r = SimpleNamespace(t=np.arange(101) * 0.01, error=np.full((101, 1), 0.2))
    # 101 samples, each standing for one 0.01 s period.
    np.testing.assert_allclose(iae(r), [0.2 * 1.01], rtol=1e-12)
    np.testing.assert_allclose(iae(r, window=(0.0, 0.5)), [0.2 * 0.51], rtol=1e-12)


def test_single_sample_run():
    r = SimpleNamespace(t=np.array([0.0]), error=np.array([[0.3, -0.4]]),
                        tau=np.array([[1.0, 2.0]]))
    np.testing.assert_allclose(rmse(r), [0.3, 0.4])
    np.testing.assert_array_equal(iae(r), [0.0, 0.0])
    np.testing.assert_array_equal(torque_total_variation(r), [0.0, 0.0])


# --- Windows ---------------------------------------------------------------------------------

def test_window_selects_inclusive_samples():
    r = small_result()
    w = (0.5, 1.5)  # samples 1, 2, 3
    np.testing.assert_allclose(rmse(r, window=w), [math.sqrt(5 / 3), 0.0], rtol=1e-15)
    np.testing.assert_array_equal(max_abs_error(r, window=w), [2.0, 0.0])
    np.testing.assert_allclose(iae(r, window=w), [0.5 * 3, 0.0], rtol=1e-15)
    # ITAE weights by the time since t = 0, not since the window start.
    np.testing.assert_allclose(itae(r, window=w), [0.5 * (0.5 + 2.0 + 0.0), 0.0], rtol=1e-15)
    # Only steps between two samples inside the window: |-1 - 1| + |1 - -1|.
    np.testing.assert_array_equal(torque_total_variation(r, window=w), [4.0, 0.0])
    np.testing.assert_allclose(rms_torque(r, window=w), [1.0, 2.0])
    np.testing.assert_allclose(tde_error_rms(r, window=w)[0], math.sqrt(1 / 3))
    assert K_hat_mean(r, window=w)[0] == 2.0
    assert K_hat_max(r, window=w)[0] == 3.0


def test_window_extending_past_the_run_uses_the_overlap():
    r = small_result()
    np.testing.assert_array_equal(rmse(r, window=(-5.0, 50.0)), rmse(r))
    np.testing.assert_allclose(rmse(r, window=(1.7, 3.0)), [2.0, 3.0])


def test_window_boundaries_on_a_rounded_grid_are_included():
    r = uniform_result()
    t = r.t
    for k in (620, 920):
        e = np.zeros((t.size, 1))
        e[k] = 1.0
        one = SimpleNamespace(t=t, error=e)
        assert max_abs_error(one, window=(6.2, 9.2))[0] == 1.0
    inside = (t >= 6.2 - 1e-9) & (t <= 9.2 + 1e-9)
    assert inside.sum() == 301
    np.testing.assert_allclose(rmse(r, window=(6.2, 9.2)),
                               np.sqrt(np.mean(r.error[inside] ** 2, axis=0)), rtol=1e-14)


def test_itae_of_adjacent_windows_adds_up():
    r = uniform_result()
    mid = 4.0
    k = 400
    shared = r.t[k] * np.abs(r.error[k]) * 0.01
    total = itae(r, window=(0.0, mid)) + itae(r, window=(mid, 10.0)) - shared
    np.testing.assert_allclose(total, itae(r), rtol=1e-12)


@pytest.mark.parametrize(
    ("window", "exc", "msg"),
    [
        ((1.5, 0.5), ParameterError, "rmse.window must be (t0, t1) with t0 < t1, got [1.5, 0.5]"),
        ((1.0, 1.0), ParameterError, "rmse.window must be (t0, t1) with t0 < t1, got [1, 1]"),
        ((5.0, 6.0), ParameterError,
         "rmse.window must select at least one sample of the run (t from 0 to 2 s), got [5, 6]"),
        ((0.6, 0.9), ParameterError,
         "rmse.window must select at least one sample of the run (t from 0 to 2 s), "
         "got [0.6, 0.9]"),
        ((0.0, NAN), ParameterError, "rmse.window must contain only finite numbers, got [0, nan]"),
        ((0.0, 1.0, 2.0), ShapeError, "rmse.window: expected shape (2,), got shape (3,)"),
        ("ab", ParameterTypeError, "rmse.window must be an array of real numbers, got 'ab'"),
    ],
)
def test_window_validation(window, exc, msg):
    with pytest.raises(exc, match=re.escape(msg)):
        rmse(small_result(), window=window)


def test_window_validation_names_the_metric():
    with pytest.raises(ParameterError, match=re.escape("iae.window must be (t0, t1)")):
        iae(small_result(), window=(2, 1))


# --- NaN handling and result validation ------------------------------------------------------

def test_nan_in_error_or_torque_propagates():
    r = small_result()
    r.error = r.error.copy()
    r.error[2, 0] = NAN
    r.tau = r.tau.copy()
    r.tau[1, 1] = NAN
    assert math.isnan(rmse(r)[0]) and not math.isnan(rmse(r)[1])
    assert math.isnan(iae(r)[0])
    assert math.isnan(torque_total_variation(r)[1])
    # A window that avoids the NaN sample is unaffected.
    assert rmse(r, window=(1.5, 2.0))[0] == pytest.approx(math.sqrt(2.0))


def test_all_nan_h_hat_gives_nan_not_a_warning():
    r = small_result()
    with np.errstate(all="raise"):
        out = tde_error_rms(r)
        K_hat_mean(r)
        K_hat_max(r)
    assert math.isnan(out[1])


@pytest.mark.parametrize(
    ("change", "exc", "msg"),
    [
        ({"t": np.array([0.0, 0.5, 0.5, 1.5, 2.0])}, ParameterError,
         "rmse.result.t must be strictly increasing, got [0, 0.5, 0.5, 1.5, 2]"),
        ({"t": np.array([0.0, 0.5, NAN, 1.5, 2.0])}, ParameterError,
         "rmse.result.t must contain only finite numbers, got [0, 0.5, nan, 1.5, 2]"),
        ({"t": np.array([])}, ParameterError, "rmse.result.t must have at least 1 sample, got []"),
        ({"error": np.zeros((4, 2))}, ShapeError,
         "rmse.result.error: expected shape (5, N), got shape (4, 2)"),
        ({"error": np.zeros(5)}, ShapeError,
         "rmse.result.error: expected shape (5, N), got shape (5,)"),
        ({"error": "oops"}, ParameterTypeError,
         "rmse.result.error must be an array of real numbers, got 'oops'"),
    ],
)
def test_result_validation(change, exc, msg):
    r = small_result()
    for key, value in change.items():
        setattr(r, key, value)
    with pytest.raises(exc, match=re.escape(msg)):
        rmse(r)


def test_missing_attribute_is_named():
    r = SimpleNamespace(t=np.arange(3.0), error=np.zeros((3, 1)))
    with pytest.raises(ParameterTypeError, match=re.escape(
            "rms_torque.result must have an attribute 'tau', got 'SimpleNamespace'")):
        rms_torque(r)
    rmse(r)  # a metric reads only what it needs


def test_mismatched_joint_counts_are_rejected():
    r = small_result()
    r.h_hat = np.zeros((5, 3))
    with pytest.raises(ShapeError, match=re.escape(
            "tde_error_rms.result must have the same number of joints (columns) in every "
            "array, got 'h (5, 2), h_hat (5, 3)'")):
        tde_error_rms(r)


# --- summary ---------------------------------------------------------------------------------

KEYS = {"rmse", "rmse_after_1s", "max_abs_error", "windows", "iae", "ise", "itae",
        "rms_torque", "tau_total_variation", "tde_error_rms", "K_hat_mean", "K_hat_max",
        "lyapunov_share", "lyapunov_ratio_max"}


def test_summary_record_by_hand():
    s = summary(small_result(), windows=[(0.5, 1.5), (1.0, 2.0)])
    assert set(s) == KEYS
    assert s["rmse"] == pytest.approx([math.sqrt(2.0), math.sqrt(9 / 5)], rel=1e-15)
    # t >= 1 s: samples 2, 3, 4.
    assert s["rmse_after_1s"] == pytest.approx([math.sqrt(8 / 3), math.sqrt(3.0)], rel=1e-15)
    assert s["max_abs_error"] == [2.0, 3.0]
    assert list(s["windows"]) == ["0.5-1.5", "1-2"]
    assert s["windows"]["0.5-1.5"] == pytest.approx([math.sqrt(5 / 3), 0.0])
    assert s["windows"]["1-2"] == s["rmse_after_1s"]
    assert s["iae"] == [3.0, 1.5]
    assert s["ise"] == [5.0, 4.5]
    assert s["itae"] == [3.25, 3.0]
    assert s["tau_total_variation"] == [6.0, 0.0]
    assert s["tde_error_rms"] == [pytest.approx(math.sqrt(5 / 4)), None]
    assert s["K_hat_mean"] == [2.5, None]
    assert s["K_hat_max"] == [4.0, None]
    # No settings: the Lyapunov hypothesis has no gain to compare with.
    assert s["lyapunov_share"] == [None, None] and s["lyapunov_ratio_max"] == [None, None]


def test_summary_is_strict_json_of_python_floats():
    s = summary(small_result(), windows={"early": (0.0, 1.0)})
    text = json.dumps(s, allow_nan=False)
    assert json.loads(text) == s
    for key, value in s.items():
        rows = value.values() if key == "windows" else [value]
        for row in rows:
            assert isinstance(row, list)
            assert all(x is None or type(x) is float for x in row)


def test_summary_matches_the_individual_metrics():
    r = uniform_result(n=3)
    s = summary(r, windows={"1-3": (1, 3), "6.2-9.2": (6.2, 9.2)})
    pairs = {"rmse": rmse, "max_abs_error": max_abs_error, "iae": iae, "ise": ise,
             "itae": itae, "rms_torque": rms_torque, "tau_total_variation":
             torque_total_variation, "tde_error_rms": tde_error_rms,
             "K_hat_mean": K_hat_mean, "K_hat_max": K_hat_max}
    for key, metric in pairs.items():
        np.testing.assert_allclose(s[key], metric(r), rtol=1e-14, err_msg=key)
    np.testing.assert_allclose(s["rmse_after_1s"], rmse(r, window=(1.0, 10.0)), rtol=1e-14)
    np.testing.assert_allclose(s["windows"]["6.2-9.2"], rmse(r, window=(6.2, 9.2)))


def test_summary_window_labels_use_g_format():
    r = uniform_result()
    s = summary(r, windows=[(1.0, 3.0), (6.2, 9.2), (0, 10)])
    assert list(s["windows"]) == ["1-3", "6.2-9.2", "0-10"]
    assert summary(r)["windows"] == {}


def test_summary_of_a_short_run_has_no_rmse_after_1s():
    r = small_result()
    for name in ("t", "error", "tau", "h", "h_hat", "K_hat"):
        setattr(r, name, getattr(r, name)[:2])  # ends at 0.5 s
    s = summary(r)
    assert s["rmse_after_1s"] == [None, None]
    json.dumps(s, allow_nan=False)


def test_summary_run_ending_exactly_at_1s():
    r = SimpleNamespace(t=np.array([0.0, 0.5, 1.0]), error=np.array([[5.0], [5.0], [-0.5]]),
                        tau=np.zeros((3, 1)), h=np.zeros((3, 1)), h_hat=np.zeros((3, 1)),
                        K_hat=np.full((3, 1), NAN))
    assert summary(r)["rmse_after_1s"] == [0.5]


def test_summary_window_validation():
    r = small_result()
    with pytest.raises(ParameterError, match=re.escape(
            "summary.windows['late'] must select at least one sample of the run "
            "(t from 0 to 2 s), got [5, 6]")):
        summary(r, windows={"late": (5, 6)})
    with pytest.raises(ShapeError, match=re.escape(
            "summary.windows[0]: expected shape (2,), got shape (3,)")):
        summary(r, windows=[(0, 1, 2)])
    with pytest.raises(ParameterTypeError, match=re.escape(
            "summary.windows must be a mapping label -> (t0, t1) or a list of (t0, t1) "
            "pairs, got 5")):
        summary(r, windows=5)
    with pytest.raises(ParameterTypeError, match=re.escape(
            "summary.windows must have string labels as keys, got 1")):
        summary(r, windows={1: (0, 1)})


# --- Properties ------------------------------------------------------------------------------

# Magnitudes well above the square root of the smallest normal float, so that squaring does not
# underflow into subnormals (which would only test floating point, not the metrics).
finite = st.one_of(st.just(0.0), st.floats(1e-6, 1e3), st.floats(-1e3, -1e-6))


@st.composite
def results(draw):
    n_samples = draw(st.integers(1, 40))
    n = draw(st.integers(1, 4))
    steps = draw(hnp.arrays(float, n_samples - 1, elements=st.floats(1e-3, 1.0)))
    t = np.concatenate([[0.0], np.cumsum(steps)])
    e = draw(hnp.arrays(float, (n_samples, n), elements=finite))
    tau = draw(hnp.arrays(float, (n_samples, n), elements=finite))
    return SimpleNamespace(t=t, error=e, tau=tau)


@given(results())
@settings(max_examples=150, deadline=None)
def test_rmse_never_exceeds_max_abs_error(r):
    assert np.all(rmse(r) <= max_abs_error(r) * (1 + 1e-12))


@given(results())
@settings(max_examples=150, deadline=None)
def test_total_variation_bounds_the_net_change(r):
    net = np.abs(r.tau[-1] - r.tau[0])
    assert np.all(torque_total_variation(r) >= net * (1 - 1e-12))


@given(results())
@settings(max_examples=100, deadline=None)
def test_ise_is_bounded_by_max_error_squared_times_span(r):
    span = np.sum(np.diff(r.t)) + (np.diff(r.t)[-1] if r.t.size > 1 else 0.0)
    assert np.all(ise(r) <= max_abs_error(r) ** 2 * span * (1 + 1e-12))


# --- The hypothesis of the paper's Lyapunov argument ----------------------------------------

def lyapunov_result(name="antsm", M_bar=(0.5, 2.0), **gains) -> SimpleNamespace:
    """Five samples; h - h_hat = [nan, 0.5, -1, 2, 0.25] on joint 1, [1, -4, 2, 0, 8] on 2."""
    h = np.array([[1.0, 1.0], [0.5, -4.0], [-1.0, 2.0], [2.0, 0.0], [0.25, 8.0]])
    h_hat = np.zeros((5, 2))
    h_hat[0, 0] = NAN
    ctrl = {"name": name, "M_bar": list(M_bar) if np.ndim(M_bar) == 1 else M_bar,
            **({"K_min": [2.0, 2.0], "rho2": [1.0, 1.0]} if not gains else gains)}
    return SimpleNamespace(t=np.arange(5) * 0.5, error=np.zeros((5, 2)), tau=np.zeros((5, 2)),
                           h=h, h_hat=h_hat, K_hat=np.full((5, 2), NAN),
                           settings={"controller": ctrl})


def test_lyapunov_metrics_by_hand():
    r = lyapunov_result()
    # delta = (h - h_hat) / M_bar: joint 1 [nan, 1, -2, 4, 0.5], joint 2 [0.5, -2, 1, 0, 4].
    np.testing.assert_array_equal(tde_delta(r)[1:], [[1.0, -2.0], [-2.0, 1.0], [4.0, 0.0],
                                                     [0.5, 4.0]])
    np.testing.assert_array_equal(lyapunov_gain(r), [2.0, 2.0])  # ANTSM: K_min
    # |delta| <= 2 on 3 of the 4 finite samples of joint 1 (the NaN one is not counted).
    np.testing.assert_array_equal(lyapunov_share(r), [3 / 4, 4 / 5])
    np.testing.assert_array_equal(lyapunov_ratio_max(r), [2.0, 2.0])
    np.testing.assert_array_equal(lyapunov_share(r, window=(0.4, 1.1)), [1.0, 1.0])
    s = summary(r)
    assert s["lyapunov_share"] == [0.75, 0.8] and s["lyapunov_ratio_max"] == [2.0, 2.0]
    # NTSM and CNTSM: the switching gain rho2.
    for name in ("ntsm", "cntsm"):
        r = lyapunov_result(name)
        np.testing.assert_array_equal(lyapunov_gain(r), [1.0, 1.0])
        np.testing.assert_array_equal(lyapunov_share(r), [2 / 4, 3 / 5])
        np.testing.assert_array_equal(lyapunov_ratio_max(r), [4.0, 4.0])


def test_lyapunov_metrics_are_nan_without_a_switching_gain():
    for r in (lyapunov_result("tdc", kp=[1.0, 1.0], kd=[1.0, 1.0]),
              lyapunov_result("computed-torque"), lyapunov_result("my-law"), small_result()):
        assert lyapunov_gain(r) is None
        assert np.isnan(lyapunov_share(r)).all() and np.isnan(lyapunov_ratio_max(r)).all()
        assert summary(r)["lyapunov_share"] == [None, None]
    task = lyapunov_result()
    task.x = task.x_d = np.zeros((5, 3))  # a task-space run: K_hat per task coordinate
    assert lyapunov_gain(task) is None
    # A zero gain: the ratio is infinite (None in the JSON-able summary).
    r = lyapunov_result(K_min=[0.0, 2.0])
    np.testing.assert_array_equal(lyapunov_ratio_max(r), [np.inf, 2.0])
    assert summary(r)["lyapunov_ratio_max"] == [None, 2.0]
    with pytest.raises(ParameterError, match="tde_delta.M_bar must be given"):
        tde_delta(small_result())
    np.testing.assert_array_equal(tde_delta(small_result(), M_bar=0.5)[1:, 0], [0, 2, 0, -4])


def test_lyapunov_metrics_with_a_full_M_bar():
    M = [[0.5, 0.1], [0.1, 0.25]]
    r = lyapunov_result(M_bar=M)
    dh = r.h - r.h_hat
    delta = tde_delta(r)
    np.testing.assert_allclose(delta[1:], np.linalg.solve(M, dh[1:].T).T, rtol=1e-14)
    assert np.isnan(delta[0]).all()  # the NaN of joint 1 reaches joint 2 through M_bar^-1
    ad = np.abs(delta[1:])
    np.testing.assert_array_equal(lyapunov_share(r), np.mean(ad <= 2.0, axis=0))
    np.testing.assert_array_equal(lyapunov_ratio_max(r), ad.max(axis=0) / 2.0)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7])
def test_tde_inverse_inverts_spd_matrices(n):
    rng = np.random.default_rng(n)
    a = rng.normal(size=(n, n))
    M = a @ a.T + 0.1 * np.eye(n)
    np.testing.assert_allclose(tde_inverse(M) @ M, np.eye(n), atol=1e-10)


def test_lyapunov_share_merges_joints_by_the_worst():
    assert METRICS["lyapunov_share"].combine == "min"
    assert METRICS["lyapunov_ratio_max"].combine == "max"
    np.testing.assert_array_equal(combine_joints("lyapunov_share", [[0.9, 1.0], [0.5, 1.0]]),
                                  [0.5, 1.0])
