"""The paper's study: its set-up, and the case-1 behaviour the paper reports."""

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.cases import paper
from tdcontrol.metrics import rmse


@pytest.fixture(scope="module")
def case1():
    return {name: paper.run(1, name) for name in ("antsm", "cntsm", "ntsm")}


def test_case1_ranking_antsm_cntsm_ntsm_on_both_joints(case1):
    r = {name: rmse(res) for name, res in case1.items()}
    assert np.all(r["antsm"] < r["cntsm"])
    assert np.all(r["cntsm"] < r["ntsm"])


def test_case1_errors_torques_and_gain(case1):
    for name, res in case1.items():
        assert res.status == "ok"
        after = res.t >= 1.0
        assert np.rad2deg(np.abs(res.error[after])).max() < 1.0, name  # well under a degree
        peak = np.abs(res.tau).max()
        assert 10.0 < peak < 100.0, name  # tens of N m
    K = case1["antsm"].K_hat
    assert K.min() >= 2.0 and K.max() <= 10.0
    assert K[0].tolist() == [2.0, 2.0]


def test_case1_K_hat_rises_after_start_and_velocity_reversals(case1):
    res = case1["antsm"]
    K = res.K_hat[:, 0]
    for t0 in (0.0, 3.0, 7.0, 11.0):  # start, and the via points where the velocity reverses
        window = (res.t > t0) & (res.t < t0 + 1.0)
        assert K[window].max() > 5.0, t0
    calm = (res.t > 5.0) & (res.t < 6.5)  # between reversals the gain falls back to K_min
    assert np.all(K[calm] == 2.0)


def test_case_definitions():
    q, dq, ddq = paper.trajectory(1).sample(np.array([0.0, 3.0, 7.0, 11.0, 15.0]))
    np.testing.assert_allclose(np.rad2deg(q[:, 0]), [0, 30, -30, 30, 0], atol=1e-12)
    np.testing.assert_allclose(dq, 0.0, atol=1e-12)
    q3, dq3, _ = paper.trajectory(3).sample(np.array([1.0, 8.5]))
    np.testing.assert_allclose(np.rad2deg(dq3[:, 0]), [15.0, 30.0])
    assert paper.case_settings(2)["noise_sigma"] == pytest.approx(3.1623e-3, rel=1e-4)
    assert paper.case_settings(3)["duration"] == 16.0
    assert paper.WINDOWS[3][2] == (12.0, 15.0)


def test_overrides_reach_the_controller_and_the_arm():
    res = paper.run(1, "antsm", eta=30.0, m2=1.2, duration=0.05)
    assert res.settings["controller"]["eta"] == [30.0, 30.0]
    assert "m2=1.2" in res.settings["plant"]["repr"]


def test_computed_torque_with_the_exact_model_tracks_closely():
    res = paper.run(1, "computed-torque", disturbance_amplitude=0.0, duration=5.0)
    assert np.rad2deg(np.abs(res.error)).max() < 0.01


def test_run_takes_plant_effects_as_simulate_does():
    effects = tc.PlantEffects(encoder_counts=4096, actuator_bandwidth=800.0)
    res = paper.run(1, "tdc", duration=0.2, effects=effects)
    b = paper.build_run(1, "tdc", duration=0.2)
    direct = tc.simulate(b.plant, b.controller, b.trajectory, duration=0.2,
                         disturbance=b.disturbance, effects=effects)
    np.testing.assert_array_equal(res.q, direct.q)
    assert res.settings["effects"] == effects.to_dict()
    assert np.abs(res.q - paper.run(1, "tdc", duration=0.2).q).max() > 1e-6
