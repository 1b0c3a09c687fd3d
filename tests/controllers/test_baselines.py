"""The comparison baselines (docs/baselines.md): PID, PD plus gravity, PD plus the nonlinear
disturbance observer and TDE with a super-twisting reaching law.

Each law's torque from ``Controller.step`` is held to an independent numpy implementation of
its sampled-data equation on a random sequence of measurements; each shows the closed-loop
property it is known for on a plant whose answer is known (the two-link arm without friction
where friction would hide it); and each runs by name where the paper's laws run: ``build``,
``paper.run``, ``robots.run``, the command line, batches and sweeps, with the default gains of
the documented rule, while the paper study's lists of controllers stay as they were and the C
export refuses them.
"""

import math

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import robots
from tdcontrol.cases import paper
from tdcontrol.controllers import PDNDOB, PID, TDESTA, PDGravity, registry
from tdcontrol.controllers import gains as G
from tdcontrol.errors import ParameterError
from tdcontrol.signals import StepDisturbance

BASELINES = ("pid", "pd-gravity", "pd-ndob", "tde-sta")
DT = 1e-3
ARM = dict(l1=1.0, l2=0.8, m1=1.0, m2=1.0, g=9.8)


# -- an independent model of the two-link arm (angles from the horizontal, point masses) ------

def arm_M(q):
    l1, l2, m1, m2 = ARM["l1"], ARM["l2"], ARM["m1"], ARM["m2"]
    c2 = math.cos(q[1])
    m12 = m2 * l2**2 + m2 * l1 * l2 * c2
    return np.array([[(m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * c2, m12],
                     [m12, m2 * l2**2]])


def arm_G(q):
    l1, l2, m1, m2, g = ARM["l1"], ARM["l2"], ARM["m1"], ARM["m2"], ARM["g"]
    g2 = m2 * g * l2 * math.cos(q[0] + q[1])
    return np.array([(m1 + m2) * g * l1 * math.cos(q[0]) + g2, g2])


def arm_b(q, dq):
    """``C(q, dq) dq + G(q)``."""
    h = ARM["m2"] * ARM["l1"] * ARM["l2"] * math.sin(q[1])
    return np.array([-h * (2 * dq[0] * dq[1] + dq[1] ** 2), h * dq[0] ** 2]) + arm_G(q)


def sequence(n=2, samples=300, seed=0):
    """Random measurements near a configuration and random references, shape (N, n) and
    (N, 3, n)."""
    rng = np.random.default_rng(seed)
    q = 0.3 + np.cumsum(rng.normal(0.0, 2e-3, (samples, n)), axis=0)
    ref = rng.normal(0.0, 0.2, (samples, 3, n))
    ref[:, 0] += 0.3
    return q, ref


def stepped(ctrl, q, ref):
    ctrl.reset(q[0])
    return np.array([ctrl.step(k * ctrl.dt, q[k], None, ref[k]).copy()
                     for k in range(q.shape[0])])


def velocities(q, dt):
    """The kernels' backward differences, ``q(-1) = q(0)``."""
    return np.diff(q, axis=0, prepend=q[:1]) / dt


# -- each law's equation, against numpy -----------------------------------------------------------

def test_pid_is_kp_e_plus_ki_integral_plus_kd_de_without_tde():
    gains = dict(Kp=np.array([250.0, 80.0]), Ki=np.array([400.0, 90.0]),
                 Kd=np.array([25.0, 6.0]))
    q, ref = sequence()
    got = stepped(PID(2, dt=DT, **gains), q, ref)
    dq = velocities(q, DT)
    e, de = ref[:, 0] - q, ref[:, 1] - dq
    z = np.cumsum(DT * e, axis=0)  # z(k) = z(k-1) + dt e(k)
    want = gains["Kp"] * e + gains["Ki"] * z + gains["Kd"] * de
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-10)
    ctrl = PID(2, dt=DT, **gains)
    stepped(ctrl, q, ref)
    np.testing.assert_allclose(ctrl.integral, z[-1], rtol=1e-12)
    # No TDE and no sliding variable.
    assert np.isnan(ctrl.h_hat).all() and np.isnan(ctrl.s).all() and np.isnan(ctrl.K_hat).all()


def test_pd_gravity_is_pd_plus_the_models_gravity():
    model = tc.TwoLinkArm(**ARM)  # with its friction: G_hat leaves friction out
    q, ref = sequence(seed=1)
    got = stepped(PDGravity(model, Kp=120.0, Kd=15.0, dt=DT), q, ref)
    dq = velocities(q, DT)
    want = (120.0 * (ref[:, 0] - q) + 15.0 * (ref[:, 1] - dq)
            + np.array([arm_G(qk) for qk in q]))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("include_friction", [False, True])
def test_pd_ndob_is_computed_torque_minus_the_observers_estimate(include_friction):
    Fv, Fc = np.array([2.0, 1.0]), np.array([0.5, 0.3])
    model = tc.TwoLinkArm(**ARM, Fv=Fv, Fc=Fc)
    kp, kd, x_inv = np.array([90.0, 110.0]), np.array([18.0, 22.0]), np.array([40.0, 25.0])
    q, ref = sequence(seed=2)
    ctrl = PDNDOB(model, kp=kp, kd=kd, X_inv=x_inv, include_friction=include_friction, dt=DT)
    got = stepped(ctrl, q, ref)
    dq = velocities(q, DT)
    z = np.zeros(2)
    want = np.empty_like(got)
    for k in range(q.shape[0]):
        e, de = ref[k, 0] - q[k], ref[k, 1] - dq[k]
        M = arm_M(q[k])
        b = arm_b(q[k], dq[k])
        if include_friction:  # at the reference velocity, as computed torque
            b = b + Fv * ref[k, 1] + Fc * np.sign(ref[k, 1])
        d_hat = z + x_inv * dq[k]  # d_hat = z + p(dq), p = X^-1 dq
        want[k] = M @ (ref[k, 2] + kp * e + kd * de) + b - d_hat
        # dz/dt = -L z + L (C dq + G - tau - p), L = X^-1 M^-1: forward Euler
        z = z + DT * x_inv * np.linalg.solve(M, b - want[k] - d_hat)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(ctrl.d_hat, d_hat, rtol=1e-10, atol=1e-8)
    assert np.isnan(ctrl.h_hat).all()


def test_tde_sta_is_tde_plus_super_twisting_on_a_linear_surface():
    n = 3
    M_bar = np.diag([0.04, 0.07, 0.02])
    lam, k1, k2 = np.array([8.0, 10.0, 12.0]), np.array([2.0, 3.0, 1.0]), 4.0
    q, ref = sequence(n=n, seed=3)
    ctrl = TDESTA(n, lam=lam, k1=k1, k2=k2, M_bar=M_bar, dt=DT)
    ctrl.reset(q[0])
    got, s_got = [], []
    for k in range(q.shape[0]):
        got.append(ctrl.step(k * DT, q[k], None, ref[k]).copy())
        s_got.append(ctrl.s.copy())
    dq = velocities(q, DT)
    ddq = np.diff(dq, axis=0, prepend=dq[:1]) / DT
    w = np.zeros(n)
    tau_prev = np.zeros(n)
    want, s_want = [], []
    for k in range(q.shape[0]):
        h_hat = tau_prev - M_bar @ ddq[k]  # eq. (4), one sample of delay
        e, de = ref[k, 0] - q[k], ref[k, 1] - dq[k]
        s = de + lam * e
        v = ref[k, 2] + lam * de + k1 * np.sqrt(np.abs(s)) * np.sign(s) + w
        w = w + DT * k2 * np.sign(s)
        tau_prev = M_bar @ v + h_hat
        want.append(tau_prev)
        s_want.append(s)
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.array(s_got), np.array(s_want), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ctrl.w, w, rtol=1e-12)
    assert np.isfinite(ctrl.h_hat).all()


def test_reset_clears_the_laws_own_state():
    q, ref = sequence(samples=50, seed=4)
    for ctrl in (PID(2), TDESTA(2), PDNDOB(tc.TwoLinkArm())):
        first = stepped(ctrl, q, ref)
        again = stepped(ctrl, q, ref)
        np.testing.assert_array_equal(first, again)


# -- closed-loop properties on known plants -------------------------------------------------------

def hold(q_d, duration):
    """A set point for ``duration`` [s]."""
    return tc.QuinticViaPoints([0.0, duration], np.array([q_d, q_d], dtype=float))


def test_pd_gravity_converges_to_a_set_point_on_the_frictionless_arm():
    arm = tc.TwoLinkArm(**ARM, Fv=0.0, Fc=0.0)
    q_d = np.array([0.6, -0.4])
    kw = dict(duration=8.0, dt=DT, substeps=2, q0=np.zeros(2))
    res = tc.simulate(arm, PDGravity(arm), hold(q_d, 8.0), **kw)
    assert res.status == "ok"
    # Takegaki and Arimoto: the set point, whatever the (positive) gains.
    np.testing.assert_allclose(res.q[-1], q_d, atol=1e-6)
    assert np.abs(res.dq[-1]).max() < 1e-5
    # Without the gravity term the same PD stops short, by G(q) / Kp.
    weightless = tc.TwoLinkArm(**{**ARM, "g": 0.0}, Fv=0.0, Fc=0.0)
    pd = tc.simulate(arm, PDGravity(weightless), hold(q_d, 8.0), **kw)
    assert np.abs(pd.q[-1] - q_d).max() > 0.05


def test_pid_removes_the_steady_error_of_a_constant_disturbance():
    arm = tc.TwoLinkArm(**ARM, Fv=0.0, Fc=0.0)
    q_d = np.array([0.3, 0.5])
    kw = dict(duration=10.0, dt=DT, substeps=2, q0=q_d,
              disturbance=StepDisturbance(1.0, [6.0, -3.0]))
    res = tc.simulate(arm, PID(2), hold(q_d, 10.0), **kw)
    assert res.status == "ok"
    np.testing.assert_allclose(res.q[-1], q_d, atol=1e-6)  # gravity and tau_d alike
    pd = tc.simulate(arm, PID(2, Ki=0.0), hold(q_d, 10.0), **kw)
    assert np.abs(pd.q[-1] - q_d).max() > 1e-2


def test_ndob_estimate_converges_to_a_constant_disturbance():
    """``Controller.step`` against the arm's own stepping: ``d_hat`` converges to
    ``d = M ddq + C dq + G - tau = -tau_d`` (the package's eq. (1) convention) and the
    compensated arm holds its set point."""
    arm = tc.TwoLinkArm(**ARM, Fv=0.0, Fc=0.0)
    ctrl = PDNDOB(arm)
    tau_d = np.array([4.0, -2.0])
    dist = StepDisturbance(0.5, tau_d)
    q_d = np.array([0.2, 0.4])
    ref = np.array([q_d, np.zeros(2), np.zeros(2)])
    arm.reset(q_d)
    q = q_d.copy()
    for k in range(3000):
        tau = ctrl.step(k * DT, q, None, ref)
        q, _ = arm.advance(k * DT, tau, DT, substeps=2, disturbance=dist)
    np.testing.assert_allclose(ctrl.d_hat, -tau_d, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(q, q_d, atol=1e-6)


def test_tde_sta_tracks_case_1():
    res = paper.run(1, "tde-sta")
    assert res.status == "ok"
    after = np.rad2deg(tc.metrics.summary(res)["rmse_after_1s"])
    assert np.all(after < 0.2)  # [deg]; measured 0.125 and 0.064 (docs/baselines.md)


# -- names, defaults and where they run -----------------------------------------------------------

def test_the_baselines_are_registered_but_stay_out_of_the_studys_lists():
    assert registry.names(comparison=True) == BASELINES
    assert registry.names() == registry.NAMES == ("antsm", "cntsm", "ntsm", "tdc",
                                                  "computed-torque")
    assert registry.names(comparison=None) == (*registry.NAMES, *BASELINES)
    assert tuple(registry.CONTROLLERS) == registry.names(comparison=None)
    assert registry.names(role="baseline", comparison=None) == ("computed-torque", *BASELINES)
    assert registry.names(model_free=False, comparison=True) == ("pd-gravity", "pd-ndob")
    for name in BASELINES:
        entry = registry.info(name)
        assert entry.comparison and entry.role == "baseline" and entry.spaces == ("joint",)
        assert "comparison" in entry.tags and entry.description
        assert registry.controller_class(name).name == name
    with pytest.raises(ParameterError, match="comparison must be True, False or None"):
        registry.names(comparison=1)


def test_build_by_name():
    arm = tc.TwoLinkArm()
    assert type(registry.build("pid", 3)) is PID and registry.build("pid", 3).n == 3
    assert registry.build("tde-sta", 2, lam=5.0).lam.tolist() == [5.0, 5.0]
    for name, cls in (("pd-gravity", PDGravity), ("pd-ndob", PDNDOB)):
        ctrl = registry.build(name, model=arm)
        assert type(ctrl) is cls and ctrl.n == 2 and ctrl.model_based
        with pytest.raises(ParameterError, match=f"must be given: '{name}' is handed a model"):
            registry.build(name, 2)
    with pytest.raises(ParameterError, match="unknown parameter 'M_bar'"):
        registry.build("pid", 2, M_bar=0.05)
    assert registry.parameters("pid") == ("Kp", "Ki", "Kd", "tau_max", "continuous_joints")
    assert registry.has_tde("tde-sta") and registry.has_tde("antsm")
    assert not any(registry.has_tde(n) for n in ("pid", "pd-gravity", "pd-ndob",
                                                 "computed-torque"))


def test_default_gains_follow_the_documented_rule():
    omega = G.PAPER_BANDWIDTH
    # Poles at -omega on a unit inertia at 1 ms: (s + omega)^3 for PID, (s + omega)^2 for PD.
    assert registry.gains_for_dt("pid", 1e-3) == {"Kp": 3 * omega**2, "Ki": omega**3,
                                                  "Kd": 3 * omega}
    assert registry.gains_for_dt("pd-gravity", 1e-3) == {"Kp": omega**2, "Kd": 2 * omega}
    assert registry.gains_for_dt("pd-ndob", 1e-3) == {"kp": 100.0, "kd": 20.0,
                                                      "X_inv": 5 * omega}
    sta = registry.gains_for_dt("tde-sta", 1e-3)
    assert sta == pytest.approx({"lam": omega, "k1": 1.5 * math.sqrt(G.STA_C),
                                 "k2": 1.1 * G.STA_C})
    # At 20 ms (T_s = 2) every rate slows as its dimension says.
    assert registry.gains_for_dt("pid", 0.02) == pytest.approx({"Kp": 75.0, "Ki": 125.0,
                                                                "Kd": 15.0})
    assert registry.gains_for_dt("tde-sta", 0.02) == pytest.approx(
        {"lam": 5.0, "k1": sta["k1"] / 2**1.5, "k2": sta["k2"] / 8})
    assert registry.gains_for_dt("pd-ndob", 0.02)["X_inv"] == pytest.approx(25.0)
    # The constructors' defaults are these; the TDE's bandwidth slows none of them.
    for name, ctrl in (("pid", PID(2, dt=0.02)), ("tde-sta", TDESTA(2, dt=0.02)),
                       ("pd-gravity", PDGravity(tc.TwoLinkArm(), dt=0.02)),
                       ("pd-ndob", PDNDOB(tc.TwoLinkArm(), dt=0.02))):
        want = registry.gains_for_dt(name, 0.02)
        assert {k: ctrl.params()[k][0] for k in want} == pytest.approx(want)
        assert registry.gains_for_dt(name, 0.02, tde_bandwidth=1.0) == want
    assert registry.tunable_gains("pid") == ("Kp", "Ki", "Kd")
    assert registry.tunable_gains("tde-sta") == ("lam", "k1", "k2", "M_bar")


def test_each_baseline_runs_a_paper_case_by_name():
    for name in BASELINES:
        run = paper.build_run(1, name, duration=0.5)
        assert run.controller.name == name
        if run.controller.model_based:  # handed the case's arm, an exact model
            assert run.controller.model.params() == paper.arm().params()
        assert paper.run(1, name, duration=0.5).status == "ok"
    assert paper.build_run(1, "tde-sta").controller.M_bar.tolist() == [[0.05, 0.0],
                                                                        [0.0, 0.05]]
    assert paper.build_run(1, "pid", Kp=50.0).controller.Kp.tolist() == [50.0, 50.0]
    assert {"Kp", "Ki", "Kd", "X_inv", "lam", "k1", "k2"} <= set(paper.OVERRIDES)


def test_the_command_line_runs_a_baseline_on_case_1(tmp_path):
    from conftest import run_cli

    status, out, err = run_cli(["run", "--case", "1", "--controller", "pid", "--duration",
                                "0.3", "--quiet", "--out", str(tmp_path)])
    assert status == 0, err
    assert (tmp_path / "results" / "pid.npz").is_file()
    assert "name = \"pid\"" in (tmp_path / "run.toml").read_text()


@pytest.mark.parametrize("name", BASELINES)
def test_a_batch_of_a_baseline_is_its_serial_runs(name):
    """The SIMD lanes know the paper's laws only: a batch of a baseline takes the run-by-run
    path (also with eight runs or more), whose numbers are the serial runs'."""
    arm = paper.arm()
    gain = {"pid": "Kp", "pd-gravity": "Kp", "pd-ndob": "kp", "tde-sta": "lam"}[name]
    values = np.linspace(60.0, 140.0, 8) if gain != "lam" else np.linspace(6.0, 14.0, 8)
    model = {"model": arm} if registry.is_model_based(name) else {}
    n = {} if model else {"n": 2}

    def make(x):
        return registry.build(name, **n, **model, **{gain: float(x)})

    kw = dict(duration=1.0, dt=DT, substeps=2, disturbance=tc.SineDisturbance(1.0, 0.5))
    traj = paper.trajectory(1)
    batch = tc.simulate_batch(arm, [make(x) for x in values], traj, **kw)
    assert list(batch.status) == ["ok"] * 8
    for r in (0, 7):
        one = tc.simulate(arm, make(values[r]), traj, **kw)
        np.testing.assert_array_equal(batch.rmse[r], tc.metrics.rmse(one))
    with pytest.raises(ParameterError, match="lanes"):
        tc.simulate_batch(arm, make(values[0]), traj, lanes="exact", **kw)


def test_a_monte_carlo_and_a_sweep_of_a_baseline(tmp_path):
    mc = paper.monte_carlo(1, "tde-sta", 2, duration=0.5)
    assert list(mc.status) == ["ok", "ok"]
    one = paper.run(1, "tde-sta", duration=0.5, m2=float(mc["m2"][1]),
                    disturbance_amplitude=float(mc["disturbance_amplitude"][1]),
                    disturbance_phase=float(mc["disturbance_phase"][1]),
                    seed=int(mc["seed"][1]))
    np.testing.assert_array_equal(mc.rmse[1], tc.metrics.rmse(one))

    from tdcontrol.studies import sweep

    spec = sweep.SweepSpec.from_dict({"sweep": {"name": "pid", "case": 1, "controller": "pid"},
                                      "fixed": {"duration": 0.3},
                                      "grid": {"Kp": [150.0, 300.0]}})
    sweep.run_sweep(spec, tmp_path / "sweep")
    table = sweep.read_results(tmp_path / "sweep").to_pandas()
    assert list(table["status"]) == ["ok", "ok"]
    assert table["rmse_j1"].iloc[0] == pytest.approx(
        tc.metrics.rmse(paper.run(1, "pid", duration=0.3, Kp=150.0))[0], rel=1e-12)


def test_the_c_export_refuses_the_baselines_it_does_not_write(tmp_path):
    """The model-free baselines, pid and tde-sta, are exported (tests/deploy); the model-based
    ones are refused."""
    from tdcontrol.deploy.export_c import EXPORTABLE

    assert "tde-sta" in EXPORTABLE and "pid" in EXPORTABLE
    for name in [b for b in BASELINES if b not in ("tde-sta", "pid")]:
        assert name not in EXPORTABLE
        with pytest.raises(ParameterError, match="controller"):
            tc.deploy.export_c(name, tmp_path / name)
        ctrl = paper.controller(name)
        with pytest.raises(ParameterError, match="controller"):
            tc.deploy.export_c(ctrl, tmp_path / name)
    assert not any(tmp_path.iterdir())


@pytest.mark.robots
def test_each_baseline_runs_a_robot_scenario():
    pytest.importorskip("mujoco")
    for name in BASELINES:
        res = robots.run("panda-payload", name, duration=0.3)
        assert res.status == "ok", (name, res.message)
        # No TDE, no TDE record; tde-sta's is the scenario's.
        assert (res.info.tde is None) == (not registry.has_tde(name))
    ctrl = robots.run("panda-payload", "pd-gravity", duration=0.3).settings["controller"]
    # Torque gains per unit inertia, times the nominal model's M_ii at the start (Kp: the
    # rate rule at the scenario's time scale 0.5, omega = 20 rad/s).
    from tdcontrol.cases import scenarios

    nominal = robots.load("panda").nominal()
    m_ii = np.diag(nominal.mass_matrix(np.array(scenarios.info("panda-payload").points[0])))
    np.testing.assert_allclose(ctrl["Kp"], 400.0 * m_ii, rtol=1e-12)
