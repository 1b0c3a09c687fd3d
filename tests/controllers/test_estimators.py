"""The controllers' velocity and acceleration estimators (``velocity=``, docs/estimators.md).

Each estimator is held to an independent implementation of its equations, written here from
docs/estimators.md (Levant's differentiator by explicit Euler on Python floats, the Kalman
filter in matrix form with its gain from the Riccati recursion), fed the same noisy sampled
sinusoid; the law is held to take the estimator's velocity and the TDE its acceleration; the
filtered TDE to low-pass the torque as the acceleration. The compiled loops run them as
``Controller.step`` does, bit for bit; the paths that cannot run them refuse them by name
(the SIMD lanes, the C export, task space). In closed loop with the paper's position noise
through the differences (case 2, variant B) both estimators cut the torque's total variation
and the TDE error on the two-link arm, by the margins measured when this was written.
"""

import dataclasses
import math

import numpy as np
import pytest

import tdcontrol as tc
from conftest import TWO_HINGE_XML
from tdcontrol.cases import paper
from tdcontrol.controllers import build, registry
from tdcontrol.controllers import estimators as EST
from tdcontrol.controllers import kernels as K
from tdcontrol.errors import ParameterError, ParameterTypeError
from tdcontrol.simulation import _lanes

DT = 1e-3
TRAJ = tc.Sinusoid(amplitude=[0.4, 0.3], frequency=[0.5, 0.8])


def noisy_sine(samples=2000, sigma=1e-3, seed=0):
    """A sampled sinusoid per joint plus Gaussian noise [rad], shape (samples, 2)."""
    t = np.arange(samples) * DT
    rng = np.random.default_rng(seed)
    q = np.stack([0.4 * np.sin(2.0 * t) + 0.1, -0.3 * np.cos(3.0 * t)], axis=1)
    return q + sigma * rng.standard_normal(q.shape)


def feed(ctrl, q):
    """``ctrl.step`` on every row of ``q`` with a zero reference; per sample the estimator's
    state (or None), the law's velocity, the filtered acceleration, ``h_hat`` and ``tau``."""
    ref = np.zeros((3, ctrl.n))
    z, dq, ddq, h_hat, tau = [], [], [], [], []
    for k, qk in enumerate(q):
        tau.append(ctrl.step(k * DT, qk, None, ref).copy())
        state = ctrl.estimator_state
        z.append(None if state is None else state.copy())
        dq.append(ctrl.state[K.ROW_DQ_PREV].copy())
        ddq.append(ctrl.state[K.ROW_DDQ_FILT].copy())
        h_hat.append(ctrl.h_hat.copy())
    arrays = [np.array(x) for x in (dq, ddq, h_hat, tau)]
    return (None if z[0] is None else np.array(z)), *arrays


def close(actual, expected, rtol=1e-12):
    """Agreement to ``rtol`` relative to each joint's largest value."""
    scale = np.max(np.abs(expected), axis=0)
    np.testing.assert_allclose(actual / scale, expected / scale, rtol=0, atol=rtol)


# -- the estimators against their equations ---------------------------------------------------

def levant_reference(q, L, substeps):
    """Levant's second-order differentiator (recursive form, lambda = 2, 1.5, 1.1), explicit
    Euler with ``substeps`` steps per sample and the sample held, seeded ``(q(0), 0, 0)``;
    the gains as docs/estimators.md gives them."""
    k0, k1, k2 = 2.0 * np.cbrt(L), 1.5 * math.sqrt(L), 1.1 * L
    h = DT / substeps
    out = np.empty((len(q), 3))
    z0, z1, z2 = float(q[0]), 0.0, 0.0
    for k, f in enumerate(q):
        for _ in range(substeps):
            e0 = z0 - f
            v0 = -k0 * abs(e0) ** (2.0 / 3.0) * np.sign(e0) + z1
            e1 = z1 - v0
            v1 = -k1 * math.sqrt(abs(e1)) * np.sign(e1) + z2
            z0, z1, z2 = z0 + h * v0, z1 + h * v1, z2 - h * k2 * np.sign(z2 - v1)
        out[k] = z0, z1, z2
    return out


def riccati_gain(dt, jerk_psd, noise_std):
    """The steady-state gain of the constant-acceleration model by iterating the Riccati
    recursion to its fixed point (not the doubling the package uses)."""
    F = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = jerk_psd * np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6],
                             [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                             [dt**3 / 6, dt**2 / 2, dt]])
    H = np.array([[1.0, 0.0, 0.0]])
    P = Q.copy()
    for _ in range(20_000):
        Pm = F @ P @ F.T + Q
        K_gain = Pm @ H.T / (H @ Pm @ H.T + noise_std**2)
        P_next = (np.eye(3) - K_gain @ H) @ Pm
        if np.max(np.abs(P_next - P)) <= 1e-16 * np.max(np.abs(P_next)):
            break
        P = P_next
    return K_gain.ravel(), F


def kalman_reference(q, gain, F):
    x = np.array([q[0], 0.0, 0.0])
    out = np.empty((len(q), 3))
    for k, f in enumerate(q):
        pred = F @ x
        x = pred + gain * (f - pred[0])
        out[k] = x
    return out


@pytest.mark.parametrize("L, substeps", [(1000.0, 1), (50.0, 4)])
def test_levant_matches_its_equations(L, substeps):
    q = noisy_sine()
    ctrl = tc.TDC(2, velocity="levant", velocity_options={"L": L, "substeps": substeps})
    np.testing.assert_allclose(ctrl.gains[K.G_V0:K.G_V2 + 1, 0],
                               [2.0 * L ** (1 / 3), 1.5 * L**0.5, 1.1 * L], rtol=1e-15)
    z, dq, ddq, _, _ = feed(ctrl, q)
    for i in range(2):
        ref = levant_reference(q[:, i], L, substeps)
        close(z[:, :, i], ref)
        close(dq[:, i], ref[:, 1])  # the law's velocity
        close(ddq[:, i], ref[:, 2])  # the TDE's acceleration (no low-pass)


@pytest.mark.parametrize("options", [None, {"jerk_psd": 1e4, "noise_std": 3e-4}])
def test_kalman_matches_its_equations(options):
    q = noisy_sine()
    ctrl = tc.NTSM(2, velocity="kalman", velocity_options=options)
    jerk = ctrl.velocity_options["jerk_psd"][0]
    noise = ctrl.velocity_options["noise_std"][0]
    if options is None:  # the default: jerk_psd dt^5 / noise_std^2 = KALMAN_RATIO
        assert noise == 1e-3
        assert math.isclose(jerk * DT**5 / noise**2, EST.KALMAN_RATIO, rel_tol=1e-12)
    gain, F = riccati_gain(DT, jerk, noise)
    np.testing.assert_allclose(ctrl.gains[K.G_V0:K.G_V2 + 1, 0], gain, rtol=1e-11)
    z, dq, ddq, _, _ = feed(ctrl, q)
    for i in range(2):
        ref = kalman_reference(q[:, i], gain, F)
        close(z[:, :, i], ref)
        close(dq[:, i], ref[:, 1])
        close(ddq[:, i], ref[:, 2])


def test_kalman_gain_solves_the_riccati_equation():
    for dt, jerk, noise in ((1e-3, 1e3, 1e-3), (1e-2, 1e3, 1e-4), (1e-4, 1.0, 1e-6)):
        gain, _ = riccati_gain(dt, jerk, noise)
        np.testing.assert_allclose(EST.kalman_gain(dt, jerk, noise), gain, rtol=1e-11)


def test_estimates_feed_the_law_and_the_tde():
    """TDC: ``tau = M_bar (ddq_d + kp e + kd (dq_d - dq_hat)) + tau(k-1) - M_bar F[ddq_hat]``
    with the estimator's velocity and acceleration, the latter low-passed by ``accel_cutoff``;
    ``alpha = 1 - exp(-2 pi f_c dt)``."""
    q = noisy_sine(600)
    ctrl = tc.TDC(2, kp=30.0, kd=9.0, M_bar=0.2, velocity="kalman", accel_cutoff=50.0)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 50.0 * DT)
    z, dq, ddq, h_hat, tau = feed(ctrl, q)
    filt = np.zeros(2)
    tau_prev = np.zeros(2)
    for k in range(len(q)):
        filt = filt + alpha * (z[k, 2] - filt)
        np.testing.assert_allclose(ddq[k], filt, rtol=1e-14, atol=1e-12)
        h = tau_prev - 0.2 * filt
        expected = 0.2 * (30.0 * (0.0 - q[k]) + 9.0 * (0.0 - z[k, 1])) + h
        np.testing.assert_allclose(h_hat[k], h, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(tau[k], expected, rtol=1e-12, atol=1e-9)
        tau_prev = tau[k]


def test_sliding_surface_takes_the_estimators_velocity():
    q = noisy_sine(300)
    ctrl = tc.ANTSM(2, velocity="levant")
    ref = np.zeros((3, 2))
    for k, qk in enumerate(q):
        ctrl.step(k * DT, qk, None, ref)
        de = -ctrl.estimator_state[1]
        s = -qk + 1.0 * np.sign(de) * np.abs(de) ** 1.2  # e + k sig(de)^a, the paper's k, a
        np.testing.assert_allclose(ctrl.s, s, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("L_samples", [1, 3])
def test_filtered_tde_low_passes_the_torque_as_the_acceleration(L_samples):
    """``h_hat(k) = F[tau](k-L) - M_bar F[ddq](k-L)``, ``F`` the acceleration's low-pass."""
    q = noisy_sine(400)
    ctrl = tc.CNTSM(2, M_bar=0.1, accel_cutoff=30.0, filtered_tde=True, L=L_samples * DT)
    plain = tc.CNTSM(2, M_bar=0.1, accel_cutoff=30.0, L=L_samples * DT)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 30.0 * DT)
    _, _, ddq, h_hat, tau = feed(ctrl, q)
    f_tau = [np.zeros(2)]  # F[tau](-1) = 0
    for k in range(len(q)):
        f_tau.append(f_tau[-1] + alpha * (tau[k] - f_tau[-1]))
    for k in range(len(q)):
        # F[tau](k-L) is f_tau[k-L+1] (f_tau[0] is sample -1); ddq of sample j is pushed at j+1
        tau_f = f_tau[max(k - L_samples + 1, 0)]
        acc = ddq[k - L_samples + 1] if k - L_samples + 1 >= 0 else np.zeros(2)
        np.testing.assert_allclose(h_hat[k], tau_f - 0.1 * acc, rtol=1e-12, atol=1e-9)
    # ... and the plain TDE is not that
    assert not np.allclose(feed(plain, q)[3], h_hat)
    assert ctrl.params()["filtered_tde"] is True and "filtered_tde" not in plain.params()


def test_start_up_seeds_the_position_with_q0_and_zero_rates():
    for velocity in ("levant", "kalman"):
        ctrl = build("tde-sta", 2, velocity=velocity)
        q0 = np.array([0.3, -0.2])
        ctrl.reset(q0)
        assert np.all(ctrl.estimator_state == 0.0)  # reset zeroes the rows ...
        ctrl.step(0.0, q0, None, np.zeros((3, 2)))  # ... the first sample seeds q(0)
        np.testing.assert_array_equal(ctrl.estimator_state, [q0, [0.0, 0.0], [0.0, 0.0]])
        ctrl.step(DT, q0 + 0.01, None, np.zeros((3, 2)))
        ctrl.reset(q0)  # a reset starts over
        ctrl.step(0.0, q0, None, np.zeros((3, 2)))
        np.testing.assert_array_equal(ctrl.estimator_state, [q0, [0.0, 0.0], [0.0, 0.0]])


def test_continuous_joints_wrap_the_innovation():
    """A joint read in (-pi, pi] that crosses pi: the estimates are those of the unwrapped
    reading."""
    t = np.arange(500) * DT
    q = np.stack([3.0 + 0.5 * t, 0.1 * t], axis=1)  # joint 1 crosses pi at t = 0.28 s
    read = q.copy()
    read[:, 0] = (read[:, 0] + np.pi) % (2 * np.pi) - np.pi
    for velocity in ("levant", "kalman"):
        wrapped = feed(tc.TDC(2, velocity=velocity, continuous_joints=[True, False]), read)
        plain = feed(tc.TDC(2, velocity=velocity), q)
        np.testing.assert_allclose(wrapped[1], plain[1], rtol=0, atol=1e-9)  # velocity
        np.testing.assert_allclose(wrapped[2], plain[2], rtol=0, atol=1e-6)  # acceleration


# -- the default keeps its bits; every path runs the estimators ------------------------------

@pytest.mark.parametrize("name", ["antsm", "tdc", "tde-sta", "pid"])
def test_default_difference_is_the_controller_without_the_option(name):
    run = paper.build_run(2, name, noise_variant="B", duration=0.5)
    plain = run.simulate()
    args = {k: val for k, val in run.controller.params().items()
            if k in registry.parameters(name) or k == "dt"}
    ctrl = build(name, 2, **args, velocity="difference")
    res = dataclasses.replace(run, controller=ctrl).simulate()
    for field in ("q", "dq", "tau", "h_hat", "s", "K_hat"):
        np.testing.assert_array_equal(getattr(res, field), getattr(plain, field), err_msg=field)
    assert ctrl.params() == run.controller.params() and repr(ctrl) == repr(run.controller)
    np.testing.assert_array_equal(ctrl.gains, run.controller.gains)
    np.testing.assert_array_equal(ctrl.icfg, run.controller.icfg)
    assert ctrl.state.shape == run.controller.state.shape
    assert res.settings["controller"] == plain.settings["controller"]


def test_default_difference_in_the_kernel_config():
    ctrl = tc.ANTSM(2)
    assert ctrl.velocity == "difference" and ctrl.velocity_options is None
    assert not ctrl.filtered_tde and ctrl.estimator_state is None
    assert ctrl.icfg[K.IC_VELOCITY] == EST.EST_DIFFERENCE and ctrl.icfg[K.IC_FILTERED_TDE] == 0
    assert "velocity" not in ctrl.params() and "velocity" not in repr(ctrl)
    # the estimator's keywords are not among the parameters the cases override by name
    assert "velocity" not in registry.parameters("antsm")
    assert registry.estimator_options("antsm") == ("velocity", "velocity_options",
                                                   "filtered_tde")
    assert registry.estimator_options("pid") == ("velocity", "velocity_options")


NOISE = tc.MeasurementNoise(1e-4, "B")
ESTIMATORS = [dict(velocity="levant"), dict(velocity="kalman"),
              dict(velocity="levant", velocity_options={"L": 300.0, "substeps": 3},
                   accel_cutoff=80.0),
              dict(accel_cutoff=40.0, filtered_tde=True),
              dict(velocity="kalman", accel_cutoff=40.0, filtered_tde=True)]


def replay(ctrl, res, q_meas):
    q_d, dq_d, ddq_d = TRAJ.sample(res.t)
    ctrl.reset(q_meas[0])
    out = np.empty_like(res.tau)
    for k in range(len(res.t)):
        out[k] = ctrl.step(res.t[k], q_meas[k], None, np.stack([q_d[k], dq_d[k], ddq_d[k]]))
    return out


@pytest.mark.parametrize("est", ESTIMATORS)
def test_fused_loop_runs_the_estimators_as_step_does(est):
    ctrl = tc.ANTSM(2, M_bar=0.02, **est)
    res = tc.simulate(tc.TwoLinkArm(), ctrl, TRAJ, duration=0.4, substeps=2, noise=NOISE,
                      seed=3)
    assert res.ok
    assert res.settings["controller"]["velocity" if "velocity" in est else "filtered_tde"]
    q_meas = res.q + NOISE.sample(np.random.default_rng(3), len(res.t), 2)
    np.testing.assert_array_equal(res.tau, replay(tc.ANTSM(2, M_bar=0.02, **est), res, q_meas))


@pytest.mark.parametrize("name", ["pid", "computed-torque", "pd-ndob", "pd-gravity", "tdc"])
def test_baselines_run_the_estimators(name):
    model = {"model": tc.TwoLinkArm()} if registry.is_model_based(name) else {}
    ctrl = build(name, 2, velocity="kalman", **model)
    assert ctrl.params()["velocity"] == "kalman"
    res = tc.simulate(tc.TwoLinkArm(), ctrl, TRAJ, duration=0.3, substeps=2, noise=NOISE,
                      seed=1)
    assert res.ok
    q_meas = res.q + NOISE.sample(np.random.default_rng(1), len(res.t), 2)
    np.testing.assert_array_equal(res.tau, replay(build(name, 2, velocity="kalman", **model),
                                                  res, q_meas))


@pytest.mark.robots
def test_mujoco_loop_runs_the_estimators_as_step_does():
    mujoco_plant = pytest.importorskip("tdcontrol.plants.mujoco")
    pytest.importorskip("mujoco")
    plant = mujoco_plant.MujocoPlant(TWO_HINGE_XML, torque_limit=None)
    for est in (dict(velocity="levant"), dict(velocity="kalman", accel_cutoff=40.0,
                                              filtered_tde=True)):
        res = tc.simulate(plant, tc.ANTSM(2, M_bar=0.02, **est), TRAJ, duration=0.2,
                          substeps=2)
        assert res.ok
        np.testing.assert_array_equal(res.tau, replay(tc.ANTSM(2, M_bar=0.02, **est), res,
                                                      res.q))


def test_batch_runs_the_estimators_run_by_run_and_the_lanes_refuse_them():
    ctrls = [tc.ANTSM(2, eta=10.0 + 5.0 * i, velocity="kalman") for i in range(_lanes.LANES)]
    batch = tc.simulate_batch(tc.TwoLinkArm(), ctrls, TRAJ, duration=0.3, substeps=2)
    assert batch.settings["lanes"] is None  # a block's worth of runs, yet not in lanes
    for r in (0, 7):
        serial = tc.simulate(tc.TwoLinkArm(), ctrls[r], TRAJ, duration=0.3, substeps=2)
        np.testing.assert_array_equal(batch["rmse"][r], serial.metrics()["rmse"])
    for lanes in ("exact", True):
        with pytest.raises(ParameterError, match="velocity= estimator") as err:
            tc.simulate_batch(tc.TwoLinkArm(), ctrls, TRAJ, duration=0.3, substeps=2,
                              lanes=lanes)
        assert err.value.name == "lanes"
    filtered = [tc.TDC(2, accel_cutoff=50.0, filtered_tde=True)] * 8
    with pytest.raises(ParameterError, match="filtered_tde"):
        tc.simulate_batch(tc.TwoLinkArm(), filtered, TRAJ, duration=0.3, lanes="exact")


def test_c_export_refuses_the_estimators(tmp_path):
    from tdcontrol.deploy import export_c

    for kwargs, name in ((dict(velocity="levant"), "velocity"),
                         (dict(velocity="kalman"), "velocity"),
                         (dict(accel_cutoff=50.0, filtered_tde=True), "filtered_tde")):
        with pytest.raises(ParameterError, match="not available in the C export") as err:
            export_c(tc.ANTSM(2, tau_max=50.0, **kwargs), tmp_path / "c")
        assert err.value.name == name
        with pytest.raises(ParameterError) as err:
            export_c("tdc", tmp_path / "c", params={"tau_max": 50.0, **kwargs})
        assert err.value.name == name
    assert not (tmp_path / "c").exists()


def test_task_space_refuses_the_estimators():
    kin = tc.TwoLinkArm().kinematics()
    with pytest.raises(ParameterError, match="not available in task space") as err:
        build("antsm", space="task", kinematics=kin, velocity="levant")
    assert err.value.name == "velocity"
    assert build("antsm", space="task", kinematics=kin, velocity="difference").name == \
        "task-antsm"


# -- bad values -------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", ["levantt", "measured", "Kalman", ""])
def test_bad_velocity_is_a_parameter_error_naming_velocity(bad):
    for make in (lambda: tc.TDC(2, velocity=bad), lambda: build("pid", 2, velocity=bad),
                 lambda: build("computed-torque", velocity=bad, model=tc.TwoLinkArm())):
        with pytest.raises(ParameterError, match="velocity must be one of 'difference', "
                                                 "'levant', 'kalman'") as err:
            make()
        assert err.value.name == "velocity" and err.value.value == bad
    with pytest.raises(ParameterTypeError) as err:
        tc.TDC(2, velocity=1)
    assert err.value.name == "velocity"


def test_bad_options_name_the_option():
    cases = [(dict(velocity="levant", velocity_options={"L": -1.0}), "velocity_options['L']"),
             (dict(velocity="levant", velocity_options={"L": 10.0, "substeps": 0}),
              "velocity_options['substeps']"),
             (dict(velocity="levant", velocity_options={"jerk_psd": 1.0}), "jerk_psd"),
             (dict(velocity="kalman", velocity_options={"noise_std": 0.0}),
              "velocity_options['noise_std']"),
             (dict(velocity="difference", velocity_options={"L": 1.0}), "velocity_options"),
             (dict(filtered_tde=True), "filtered_tde")]
    for kwargs, name in cases:
        with pytest.raises(ParameterError) as err:
            tc.ANTSM(2, **kwargs)
        assert err.value.name == name, (kwargs, err.value)
    with pytest.raises(ParameterTypeError):
        tc.ANTSM(2, velocity="kalman", velocity_options=[1.0])
    with pytest.raises(ParameterError) as err:  # PID has no TDE to filter
        build("pid", 2, filtered_tde=True)
    assert err.value.name == "filtered_tde"


def test_options_round_trip_through_params_and_build():
    ctrl = build("cntsm", 2, velocity="levant", velocity_options={"L": [500.0, 800.0]})
    params = ctrl.params()
    assert params["velocity_options"] == {"L": [500.0, 800.0], "substeps": 1}
    again = build("cntsm", **params)
    np.testing.assert_array_equal(again.gains, ctrl.gains)
    np.testing.assert_array_equal(again.icfg, ctrl.icfg)
    assert "velocity='levant'" in repr(ctrl)


def test_pickled_controller_keeps_its_estimator():
    import pickle

    q = noisy_sine(50)
    ctrl = tc.ANTSM(2, velocity="kalman")
    feed(ctrl, q[:20])
    copy = pickle.loads(pickle.dumps(ctrl))
    np.testing.assert_array_equal(feed(copy, q[20:])[4], feed(ctrl, q[20:])[4])


# -- closed loop with position noise ----------------------------------------------------------

def _noisy_case(velocity, M_bar, seed):
    """Paper case 2 with its noise through the differences (variant B, sigma = 3.16e-3 rad),
    3 s, ANTSM with the paper's gains and ``M_bar``."""
    run = paper.build_run(2, "antsm", noise_variant="B", duration=3.0, seed=seed)
    gains = {k: paper.PAPER_GAINS[k] for k in paper.CONTROLLER_PARAMETERS["antsm"]
             if k in paper.PAPER_GAINS}
    ctrl = build("antsm", 2, **{**gains, "M_bar": M_bar}, velocity=velocity)
    res = dataclasses.replace(run, controller=ctrl).simulate()
    assert res.ok, (velocity, M_bar, res.message)
    m = res.metrics()
    return np.array(m["tau_total_variation"]), np.array(m["tde_error_rms"])


@pytest.mark.parametrize("seed", [0, 1])
def test_estimators_reduce_torque_variation_and_tde_error_under_noise(seed):
    """Measured (seeds 0, 1, 2) when written: with the paper's ``M_bar = 0.05`` the Kalman
    filter's defaults cut the total variation to 0.23-0.25 and the TDE error to 0.37-0.39 of
    the differences'; Levant's differentiator (L = 1000) needs a smaller ``M_bar`` (it
    diverged with 0.05, see docs/estimators.md): with 0.01 it cuts them to 0.0022-0.0033 and
    0.06-0.11, and the Kalman filter to 0.23-0.24 and 0.30-0.36."""
    tv_d, tde_d = _noisy_case("difference", 0.05, seed)
    tv_k, tde_k = _noisy_case("kalman", 0.05, seed)
    assert np.all(tv_k < 0.3 * tv_d) and np.all(tde_k < 0.45 * tde_d)
    tv_d, tde_d = _noisy_case("difference", 0.01, seed)
    tv_l, tde_l = _noisy_case("levant", 0.01, seed)
    assert np.all(tv_l < 0.01 * tv_d) and np.all(tde_l < 0.2 * tde_d)
    tv_k, tde_k = _noisy_case("kalman", 0.01, seed)
    assert np.all(tv_k < 0.3 * tv_d) and np.all(tde_k < 0.45 * tde_d)


def test_estimators_are_model_free():
    """The estimators' module reads no plant: it imports nothing of tdcontrol.plants."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(EST.__file__).read_text(encoding="utf-8"))
    names = [a.name for node in ast.walk(tree) if isinstance(node, ast.Import)
             for a in node.names]
    names += [node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    assert not any("plants" in name for name in names), names


# -- the design's verification runs with the estimator ----------------------------------------

@pytest.mark.slow
def test_design_verifies_with_the_estimator():
    from tdcontrol.studies.design import design

    kw = dict(dt=0.01, duration=2.0, n_samples=20, compare=("tdc",))
    plain = design(tc.TwoLinkArm(), **kw)
    d = design(tc.TwoLinkArm(), velocity="kalman", velocity_options={"noise_std": 1e-4}, **kw)
    assert d.velocity == "kalman" and d.velocity_options["noise_std"] == [1e-4, 1e-4]
    ctrl = d.results["tdc"].settings["controller"]
    assert ctrl["velocity"] == "kalman" and "velocity" not in plain.results["tdc"].settings[
        "controller"]
    assert not np.array_equal(d.results["tdc"].tau, plain.results["tdc"].tau)
    assert "velocity" not in str(d.document)  # the run file has no key for it
    with pytest.raises(ParameterError) as err:
        design(tc.TwoLinkArm(), velocity="levantt", **kw)
    assert err.value.name == "velocity"


@pytest.mark.slow
def test_design_command_takes_velocity(tmp_path, capsys):
    from tdcontrol.cli import main

    out = tmp_path / "two-link"
    assert main(["design", "--robot", "two-link", "--dt", "0.01", "--duration", "2",
                 "--samples", "20", "--compare", "tdc", "--velocity", "kalman",
                 "--velocity-option", "noise_std=1e-4", "--velocity-option", "jerk_psd=1e3",
                 "--out", str(out)]) == 0
    assert ("velocity kalman {'jerk_psd': [1000.0, 1000.0], 'noise_std': [0.0001, 0.0001]}"
            in capsys.readouterr().out)
    assert "velocity='kalman'" in (out / "report.md").read_text()
    # an option that is not KEY=VALUE is a usage error, in one line
    assert main(["design", "--robot", "two-link", "--dt", "0.01", "--velocity", "levant",
                 "--velocity-option", "L"]) == 2
    assert "--velocity-option: must be KEY=VALUE" in capsys.readouterr().err
