"""Measurement and actuation delays in the simulated loop (``simulate``, ``simulate_batch``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import tdcontrol as tc
from conftest import TWO_HINGE_XML
from tdcontrol.errors import ParameterError, ParameterTypeError

GOLDEN = Path(__file__).parents[1] / "data" / "loop_delay0.npz"
TRAJ = tc.Sinusoid(0.4, 0.5, offset=0.2, n=2)


def golden_runs(**delays):
    """The runs whose arrays ``data/loop_delay0.npz`` holds, as computed before the loop had
    delays (regenerate with ``np.savez_compressed(GOLDEN, **golden_runs())`` only on purpose)."""
    dist = tc.SineDisturbance(amplitude=1.0, frequency=2.0)
    out = {}
    r = tc.simulate(tc.TwoLinkArm(), tc.ANTSM(2, tau_max=20.0), TRAJ, duration=0.5, substeps=2,
                    disturbance=dist, noise=tc.MeasurementNoise(1e-4, "B"), seed=3, **delays)
    out["antsm_q"], out["antsm_tau"], out["antsm_h_hat"] = r.q, r.tau, r.h_hat
    r = tc.simulate(tc.TwoLinkArm(), tc.TDC(2), TRAJ, duration=0.5, substeps=2,
                    noise=tc.MeasurementNoise(1e-4, "A"), seed=4, velocity="measured", **delays)
    out["tdc_q"], out["tdc_tau"] = r.q, r.tau
    b = tc.simulate_batch([tc.TwoLinkArm(m2=m) for m in (0.5, 1.0, 2.0)], tc.NTSM(2), TRAJ,
                          duration=0.5, substeps=2, noise=tc.MeasurementNoise(1e-4, "B"),
                          seed=[1, 2, 3], series=["q", "tau"], threads=1, **delays)
    out["batch_rmse"], out["batch_q"], out["batch_tau"] = b.rmse, b.series["q"], b.series["tau"]
    return out


def test_zero_delays_give_the_numbers_of_the_loop_without_delays():
    old = np.load(GOLDEN)
    for delays in ({}, {"measurement_delay": 0, "actuation_delay": 0}):
        new = golden_runs(**delays)
        assert set(new) == set(old.files)
        for key in old.files:
            np.testing.assert_array_equal(new[key], old[key], err_msg=key)


def measurements(res, noise, seed):
    """The positions the controller was given: the true ones plus the noise ``simulate`` drew."""
    draws = noise.sample(np.random.default_rng(seed), len(res.t), res.n)
    return res.q + draws


def replay(ctrl, res, q_meas, seen_index):
    """``Controller.step`` fed ``q_meas[seen_index(k)]`` at each sample ``k``."""
    q_d, dq_d, ddq_d = TRAJ.sample(res.t)
    ctrl.reset(q_meas[0])
    out = np.empty_like(res.tau)
    for k in range(len(res.t)):
        out[k] = ctrl.step(res.t[k], q_meas[seen_index(k)], None,
                           np.stack([q_d[k], dq_d[k], ddq_d[k]]))
    return out


@pytest.mark.parametrize("d", [1, 4])
def test_measurement_delay_is_the_measurement_of_d_samples_earlier(d):
    noise = tc.MeasurementNoise(1e-4, "B")
    res = tc.simulate(tc.TwoLinkArm(), tc.ANTSM(2), TRAJ, duration=0.3, substeps=2,
                      noise=noise, seed=5, measurement_delay=d)
    assert res.ok and res.settings["measurement_delay"] == d
    q_meas = measurements(res, noise, 5)
    commanded = replay(tc.ANTSM(2), res, q_meas, lambda k: max(k - d, 0))
    np.testing.assert_array_equal(res.tau, commanded)
    # ... and not the current one: the delay changed what the controller did.
    assert not np.array_equal(res.tau, replay(tc.ANTSM(2), res, q_meas, lambda k: k))


@pytest.mark.parametrize("d", [1, 3])
def test_actuation_delay_shifts_the_applied_torque_by_d_samples(d):
    res = tc.simulate(tc.TwoLinkArm(), tc.CNTSM(2), TRAJ, duration=0.3, substeps=2,
                      actuation_delay=d)
    assert res.ok and res.settings["actuation_delay"] == d
    commanded = replay(tc.CNTSM(2), res, res.q, lambda k: k)
    np.testing.assert_array_equal(res.tau[d:], commanded[:-d])
    np.testing.assert_array_equal(res.tau[:d], np.zeros((d, 2)))
    assert np.any(commanded[:d] != 0.0)


def test_batch_with_delays_is_simulate_with_delays():
    delays = {"measurement_delay": 2, "actuation_delay": 1}
    noise = tc.MeasurementNoise(1e-4, "B")
    plants = [tc.TwoLinkArm(m2=m) for m in (0.8, 1.5)]
    b = tc.simulate_batch(plants, tc.ANTSM(2), TRAJ, duration=0.3, substeps=2, noise=noise,
                          seed=[7, 8], series=["q", "tau"], threads=1, **delays)
    assert b.settings["measurement_delay"] == 2 and b.settings["actuation_delay"] == 1
    for r, plant in enumerate(plants):
        res = tc.simulate(plant, tc.ANTSM(2), TRAJ, duration=0.3, substeps=2, noise=noise,
                          seed=7 + r, **delays)
        np.testing.assert_array_equal(b.series["tau"][r], res.tau)
        np.testing.assert_array_equal(b.series["q"][r], res.q)


@pytest.mark.robots
def test_engine_plant_delays_match_the_compiled_loop_semantics():
    """The MuJoCo stepping path delays as the fused loop does (checked by the same replays)."""
    mujoco_plant = pytest.importorskip("tdcontrol.plants.mujoco")
    pytest.importorskip("mujoco")
    plant = mujoco_plant.MujocoPlant(TWO_HINGE_XML, torque_limit=None)
    res = tc.simulate(plant, tc.ANTSM(2), TRAJ, duration=0.2, substeps=2, measurement_delay=3)
    np.testing.assert_array_equal(res.tau, replay(tc.ANTSM(2), res, res.q,
                                                  lambda k: max(k - 3, 0)))
    res = tc.simulate(plant, tc.ANTSM(2), TRAJ, duration=0.2, substeps=2, actuation_delay=2)
    commanded = replay(tc.ANTSM(2), res, res.q, lambda k: k)
    np.testing.assert_array_equal(res.tau[2:], commanded[:-2])
    np.testing.assert_array_equal(res.tau[:2], np.zeros((2, 2)))


@pytest.mark.parametrize("func", [tc.simulate, tc.simulate_batch])
def test_delays_are_bounded_whole_numbers(func):
    own = func.__name__
    args = (tc.TwoLinkArm(), tc.TDC(2), TRAJ)
    with pytest.raises(ParameterError, match=rf"^{own}.measurement_delay must be an integer in "
                                             r"\[0, 1000\], got 1001$"):
        func(*args, duration=0.01, measurement_delay=1001)
    with pytest.raises(ParameterError, match=rf"^{own}.actuation_delay must be an integer in "
                                             r"\[0, 1000\], got -1$"):
        func(*args, duration=0.01, actuation_delay=-1)
    with pytest.raises(ParameterTypeError, match=rf"^{own}.actuation_delay must be an integer, "
                                                 r"got 0.5$"):
        func(*args, duration=0.01, actuation_delay=0.5)


def test_paper_run_and_monte_carlo_pass_the_delays_on():
    plain = tc.paper.run(1, "tdc", duration=0.2)
    late = tc.paper.run(1, "tdc", duration=0.2, measurement_delay=2, actuation_delay=1)
    assert (late.settings["measurement_delay"], late.settings["actuation_delay"]) == (2, 1)
    assert (plain.settings["measurement_delay"], plain.settings["actuation_delay"]) == (0, 0)
    np.testing.assert_array_equal(late.tau[0], np.zeros(2))  # nothing arrived yet
    assert not np.array_equal(late.q, plain.q)
    mc = tc.paper.monte_carlo(1, "tdc", 2, duration=0.2, actuation_delay=3, threads=1)
    assert mc.settings["actuation_delay"] == 3
    with pytest.raises(ParameterError, match=r"simulate.measurement_delay must be an integer "
                                             r"in \[0, 1000\], got 2000"):
        tc.paper.run(1, "tdc", duration=0.2, measurement_delay=2000)


@pytest.mark.robots
@pytest.mark.slow
def test_robot_scenarios_pass_the_delays_on():
    pytest.importorskip("mujoco")
    from tdcontrol.cases import scenarios

    res = scenarios.run_scenario("panda-payload", "tdc", duration=0.05, actuation_delay=2)
    assert res.settings["actuation_delay"] == 2
    assert "actuation_delay" not in res.info.scenario
    np.testing.assert_array_equal(res.tau[:2], np.zeros((2, 7)))
