"""simulate(): integration order, sampled-data semantics, noise variants, divergence, Result I/O."""

import json

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.cases import paper
from tdcontrol.errors import ResultFileError, SimulationDiverged


def _tdc_run(substeps, dt=0.01, duration=1.0):
    # Smooth closed loop (no Coulomb friction, no sign functions): the state at the sample
    # instants converges with the integrator's order in h = dt / substeps.
    arm = tc.TwoLinkArm(Fc=0.0)
    traj = tc.Sinusoid(amplitude=[0.5, 0.3], frequency=[0.5, 0.8])
    ctrl = tc.TDC(2, kp=20.0, kd=8.0, M_bar=0.5, L=dt, dt=dt)
    return tc.simulate(arm, ctrl, traj, duration=duration, dt=dt, substeps=substeps,
                       disturbance=tc.SineDisturbance(1.0, 0.5), q0=[0.1, -0.1])


def test_rk4_is_fourth_order():
    ref = _tdc_run(512)
    subs = np.array([4, 8, 16, 32])
    errs = [np.abs(_tdc_run(s).q[-1] - ref.q[-1]).max() for s in subs]
    slope = -np.polyfit(np.log(subs), np.log(errs), 1)[0]
    assert 3.7 < slope < 4.3, (errs, slope)


def test_torque_is_held_between_samples():
    # With a single substep per sample the plant sees the torque of the sample only: the run
    # is reproduced by a hand-written ZOH + RK4 loop over the controller's torques.
    res = _tdc_run(1, duration=0.2)
    arm = tc.TwoLinkArm(Fc=0.0)
    q, dq = res.q[0].copy(), res.dq[0].copy()
    h = 0.01
    for k in range(len(res.t) - 1):
        tau = res.tau[k]

        def f(t, q, dq, tau=tau):
            return arm.accel(t, q, dq, tau, np.sin(np.pi * t) * np.ones(2))

        t = res.t[k]
        k1v = f(t, q, dq)
        k2v = f(t + h / 2, q + h / 2 * dq, dq + h / 2 * k1v)
        k3v = f(t + h / 2, q + h / 2 * (dq + h / 2 * k1v), dq + h / 2 * k2v)
        k4v = f(t + h, q + h * (dq + h / 2 * k2v), dq + h * k3v)
        q, dq = (q + h / 6 * (dq + 2 * (dq + h / 2 * k1v) + 2 * (dq + h / 2 * k2v)
                              + (dq + h * k3v)),
                 dq + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))
        np.testing.assert_allclose(q, res.q[k + 1], rtol=0, atol=1e-12)


def test_result_shapes_and_fields():
    res = paper.run(1, "antsm", duration=0.5)
    assert res.status == "ok" and res.message == ""
    assert res.t.shape == (501,)
    for name in ("q", "dq", "q_d", "dq_d", "error", "tau", "h", "h_hat", "K_hat", "s"):
        assert getattr(res, name).shape == (501, 2), name
    np.testing.assert_array_equal(res.error, res.q_d - res.q)
    assert res.settings["controller"]["name"] == "antsm"
    json.dumps(res.settings)  # settings are JSON-able


def test_h_is_tau_minus_M_bar_ddq():
    res = paper.run(1, "cntsm", duration=0.3)
    arm = paper.arm()
    for k in (10, 100, 250):
        tau_d = np.sin(np.pi * res.t[k]) * np.ones(2)
        ddq = arm.accel(res.t[k], res.q[k], res.dq[k], res.tau[k], tau_d)
        np.testing.assert_allclose(res.h[k], res.tau[k] - 0.05 * ddq, rtol=1e-12, atol=1e-12)


def test_runs_are_deterministic_for_a_seed():
    a = paper.run(2, "antsm", duration=0.3, seed=4)
    b = paper.run(2, "antsm", duration=0.3, seed=4)
    c = paper.run(2, "antsm", duration=0.3, seed=5)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert not np.array_equal(a.tau, c.tau)


def test_noise_variant_A_with_zero_sigma_is_case_1_exactly():
    case1 = paper.run(1, "antsm", duration=0.5)
    quiet = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                        duration=0.5, disturbance=tc.SineDisturbance(1.0, 0.5),
                        noise=tc.MeasurementNoise(0.0, "A"))
    np.testing.assert_array_equal(case1.tau, quiet.tau)


def test_variant_B_propagates_noise_through_the_differences():
    a = paper.run(2, "antsm", duration=1.0, noise_variant="A")
    b = paper.run(2, "antsm", duration=1.0, noise_variant="B")
    # Differentiating 3.16e-3 rad of noise twice at 1 kHz: torques of hundreds of N m.
    assert np.abs(b.tau).max() > 10 * np.abs(a.tau).max()
    assert a.settings["noise"]["variant"] == "A" and b.settings["noise"]["variant"] == "B"


def test_band_limited_noise_sigma():
    noise = tc.MeasurementNoise.band_limited(1e-8, 1e-3)
    assert float(noise.sigma) == pytest.approx(np.sqrt(1e-5))
    draws = noise.sample(np.random.default_rng(0), 200000, 2)
    assert draws.std() == pytest.approx(np.sqrt(1e-5), rel=0.01)


def test_callable_disturbance_matches_the_compiled_sine():
    kw = dict(duration=0.4)
    sine = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                       disturbance=tc.SineDisturbance(1.0, 0.5), **kw)
    func = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                       disturbance=tc.CallableDisturbance(lambda t: np.sin(np.pi * t)), **kw)
    np.testing.assert_allclose(func.q, sine.q, rtol=0, atol=1e-13)


def test_step_and_sum_disturbances():
    d = tc.SineDisturbance(2.0, 1.0) + tc.StepDisturbance(0.5, [1.0, -1.0])
    np.testing.assert_allclose(d.evaluate(0.25, 2), [2.0, 2.0])  # before the step
    np.testing.assert_allclose(d.evaluate(0.75, 2), [-1.0, -3.0], atol=1e-12)  # after it
    a = tc.simulate(paper.arm(), paper.controller("tdc"), paper.trajectory(1), duration=1.0,
                    disturbance=d)
    b = tc.simulate(paper.arm(), paper.controller("tdc"), paper.trajectory(1), duration=1.0,
                    disturbance=tc.CallableDisturbance(lambda t: d.evaluate(t, 2)))
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-12)


class SteppingArm(tc.Plant):
    """The two-link arm stepped in Python with RK4: exercises the engine-plant path."""

    n = 2

    def __init__(self):
        self.arm = paper.arm()

    def mass_matrix(self, q):
        return self.arm.mass_matrix(q)

    def bias(self, q, dq):
        return self.arm.bias(q, dq)

    def friction(self, dq):
        return self.arm.friction(dq)

    def reset(self, q0, dq0):
        self.q, self.dq = np.array(q0, float), np.array(dq0, float)

    def advance(self, t, tau, dt, substeps, disturbance):
        h = dt / substeps
        q, dq = self.q, self.dq

        def f(s, q, dq):
            return self.arm.accel(s, q, dq, tau, disturbance(s))

        for j in range(substeps):
            s = t + j * h
            k1v = f(s, q, dq)
            k2q, k2v = dq + h / 2 * k1v, f(s + h / 2, q + h / 2 * dq, dq + h / 2 * k1v)
            k3q, k3v = dq + h / 2 * k2v, f(s + h / 2, q + h / 2 * k2q, dq + h / 2 * k2v)
            k4q, k4v = dq + h * k3v, f(s + h, q + h * k3q, dq + h * k3v)
            q = q + h / 6 * (dq + 2 * k2q + 2 * k3q + k4q)
            dq = dq + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        self.q, self.dq = q, dq
        return q, dq


def test_engine_path_matches_the_fused_loop():
    kw = dict(duration=0.3, disturbance=tc.SineDisturbance(1.0, 0.5))
    fused = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1), **kw)
    stepped = tc.simulate(SteppingArm(), paper.controller("antsm"), paper.trajectory(1), **kw)
    np.testing.assert_allclose(stepped.q, fused.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(stepped.tau, fused.tau, rtol=0, atol=1e-6)
    np.testing.assert_allclose(stepped.h, fused.h, rtol=0, atol=1e-6)


def test_divergence_is_a_status_with_time_joint_and_value():
    # M_bar far above the arm's inertia breaks the TDE stability condition.
    res = paper.run(1, "tdc", M_bar=1.0, duration=3.0)
    assert res.status == "diverged"
    assert res.message.startswith("diverged at t = ")
    assert "joint 2 velocity exceeds the bound (value" in res.message
    assert len(res.t) < 3001
    assert np.all(np.isfinite(res.q))  # the samples kept are the good ones
    with pytest.raises(SimulationDiverged) as info:
        tc.simulate(paper.arm(), paper.controller("tdc", M_bar=1.0), paper.trajectory(1),
                    duration=3.0, disturbance=tc.SineDisturbance(1.0, 0.5), throw=True)
    assert info.value.result.status == "diverged"
    np.testing.assert_array_equal(info.value.result.q, res.q)


def test_bounds_are_configurable():
    res = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1), duration=2.0,
                      bounds={"q_max": 0.05})
    assert res.status == "diverged"
    assert "position exceeds the bound" in res.message
    assert np.abs(res.q[-1]).max() <= 0.05


def test_result_save_load_round_trip(tmp_path):
    res = paper.run(1, "antsm", duration=0.2)
    path = res.save(tmp_path / "run.npz")
    back = tc.Result.load(path)
    for name in ("t", "q", "tau", "h_hat", "K_hat", "s"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    assert back.settings == json.loads(json.dumps(res.settings))
    assert back.status == res.status
    assert not list(tmp_path.glob("*.tmp"))


def test_load_rejects_truncated_and_foreign_files(tmp_path):
    res = paper.run(1, "antsm", duration=0.2)
    path = res.save(tmp_path / "run.npz")
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultFileError, match="is not a readable tdcontrol result file"):
        tc.Result.load(tmp_path / "cut.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ResultFileError, match="is not a readable tdcontrol result file"):
        tc.Result.load(tmp_path / "other.npz")
    with pytest.raises(ResultFileError, match="no such file"):
        tc.Result.load(tmp_path / "missing.npz")


def test_result_arrays_are_read_only():
    res = paper.run(1, "antsm", duration=0.05)
    with pytest.raises(ValueError):
        res.q[0, 0] = 1.0


class ClippingArm(SteppingArm):
    """An arm whose actuators saturate at ``limit`` [N m], whatever the controller commands."""

    def __init__(self, limit):
        super().__init__()
        self.limit = np.asarray(limit, dtype=float)

    @property
    def torque_limit(self):
        return self.limit

    def advance(self, t, tau, dt, substeps, disturbance):
        return super().advance(t, np.clip(tau, -self.limit, self.limit), dt, substeps,
                               disturbance)


@pytest.mark.slow
def test_tde_fed_the_applied_torque_does_not_wind_up():
    # Joint 2 needs about 15 N m at the start of case 1; its actuator gives 14. A controller
    # that knows the limit feeds the applied torque to its TDE; one that does not feeds the
    # commanded torque, its estimate runs away and the tracking degrades.
    limit = [45.0, 14.0]
    runs = {}
    for aware in (False, True):
        ctrl = paper.controller("antsm", tau_max=limit if aware else None)
        runs[aware] = tc.simulate(ClippingArm(limit), ctrl, paper.trajectory(1), duration=4.0,
                                  substeps=2,
                                  disturbance=tc.SineDisturbance(1.0, 0.5))
    tde_err = {k: np.abs(r.h - r.h_hat)[:, 1].max() for k, r in runs.items()}
    rmse2 = {k: tc.metrics.rmse(r)[1] for k, r in runs.items()}
    assert tde_err[True] < 5.0 < 100.0 < tde_err[False]
    assert rmse2[True] < 0.5 * rmse2[False]
    assert np.abs(runs[True].tau[:, 1]).max() == pytest.approx(14.0, abs=1e-9)  # it saturated


def test_a_blow_up_inside_a_substep_is_reported_as_the_state_not_the_mass_matrix():
    # M_bar = 50 kg m^2 (far above the arm's inertia) makes the state non-finite within one
    # sample; the message names the joint instead of blaming the mass matrix.
    res = paper.run(1, "tdc", M_bar=50.0, duration=1.0)
    assert res.status == "diverged"
    assert "state became non-finite" in res.message or "exceeds the bound" in res.message
    assert "joint" in res.message
    assert "mass matrix" not in res.message


def test_saved_results_get_ordinary_permissions_and_no_stray_files(tmp_path):
    import os
    import stat

    res = paper.run(1, "antsm", duration=0.05)
    path = res.save(tmp_path / "r.npz")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]


def test_result_shares_the_memoised_reference_and_keeps_only_logged_rows():
    """Two runs on one reference share its read-only samples; a run that stops early keeps
    only the rows the loop wrote (no NaN in them), the log's rows after the stop are NaN."""
    a = paper.run(1, "antsm", duration=0.3)
    b = paper.run(1, "cntsm", duration=0.3)
    assert np.shares_memory(a.q_d, b.q_d) and np.shares_memory(a.t, b.t)
    assert not a.q_d.flags.writeable and not a.dq_d.flags.writeable
    np.testing.assert_array_equal(a.error, a.q_d - a.q)
    q_d, dq_d, _ = paper.trajectory(1).sample(np.arange(301) * 1e-3)
    np.testing.assert_array_equal(a.q_d, q_d)
    np.testing.assert_array_equal(a.dq_d, dq_d)
    stopped = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                          duration=2.0, bounds={"q_max": 0.05})
    assert stopped.status == "diverged" and stopped.t.size < 2001
    for name in ("q", "dq", "tau", "h", "h_hat", "K_hat", "s"):
        assert np.isfinite(getattr(stopped, name)).all(), name
    log = stopped.q.base
    assert log.shape == (7, 2001, 2)
    assert np.isnan(log[:, stopped.t.size:]).all()
