"""Plant effects (tdcontrol.PlantEffects): each against an independent numpy integration of its
equations, bit-for-bit unchanged numbers when off, the checks, run files and batches.

The reference replays the torque the fused loop logged (held over each sample) through a numpy
RK4 of the two-link arm of docs/equations.md written here from its equations, with the effect's
own states (LuGre z, actuator torque) in the RK4 state vector, and compares the trajectory."""

import math

import numpy as np
import pytest
from test_python_plant import PythonTwoLink

import tdcontrol as tc
from tdcontrol import paper
from tdcontrol.errors import ParameterError, ParameterTypeError, ShapeError
from tdcontrol.simulation import simulate_batch

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow

DURATION = 0.3
SUBSTEPS = 10
ARM = dict(l1=1.0, l2=0.8, m1=1.0, m2=1.0, g=9.8, Fv=np.array([5.0, 5.0]),
           Fc=np.array([5.0, 5.0]))


def _arm_accel(q, dq, u):
    """ddq of the two-link arm (point masses, angles from the horizontal) under the torque
    ``u`` reaching eq. (1), its own friction Fv dq + Fc sgn(dq) included."""
    l1, l2, m1, m2, g = ARM["l1"], ARM["l2"], ARM["m1"], ARM["m2"], ARM["g"]
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    M = np.array([[l2**2 * m2 + 2 * l1 * l2 * m2 * c2 + l1**2 * (m1 + m2),
                   l2**2 * m2 + l1 * l2 * m2 * c2],
                  [l2**2 * m2 + l1 * l2 * m2 * c2, l2**2 * m2]])
    hh = l1 * l2 * m2 * s2
    cdq = np.array([-hh * dq[1] ** 2 - 2 * hh * dq[0] * dq[1], hh * dq[0] ** 2])
    grav = np.array([l2 * m2 * g * np.cos(q[0] + q[1]) + (m1 + m2) * l1 * g * np.cos(q[0]),
                     l2 * m2 * g * np.cos(q[0] + q[1])])
    fr = ARM["Fv"] * dq + ARM["Fc"] * np.sign(dq)
    return np.linalg.solve(M, u - cdq - grav - fr)


def _rates(x, tau, fx, accel=_arm_accel):
    """d/dt of the state x = (q, dq, z, tau_a, theta, dtheta), each of n, with the effects of
    the dict ``fx`` (the equations of docs/plant-effects.md) on the plant ``accel(q, dq, u)``."""
    n = x.size // 6
    q, dq, z, ta = x[0:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:4 * n]
    th, dth = x[4 * n:5 * n], x[5 * n:]
    if "bandwidth" in fx:
        m, dta = ta.copy(), fx["bandwidth"] * (tau - ta)
    else:
        m, dta = tau.copy(), np.zeros(n)
    if "ripple" in fx:
        a, periods = fx["ripple"]
        m = m * (1 + a * np.sin(periods * (th if "elastic" in fx else q)))
    ddth = np.zeros(n)
    if "elastic" in fx:  # the two-mass joint: the spring's torque reaches the link
        K, D, B = fx["elastic"]
        spring = K * (th - q) + D * (dth - dq)
        ddth = (m - spring) / B
        m = spring
    f = np.zeros(n)
    if "stribeck" in fx:
        s = fx["stribeck"]
        sign = np.tanh(dq / s["smoothing"]) if s["smoothing"] > 0 else np.sign(dq)
        level = s["Fc"] + (s["Fs"] - s["Fc"]) * np.exp(-np.abs(dq / s["vs"]) ** s["delta"])
        f += level * sign + s["Fv"] * dq
    dz = np.zeros(n)
    if "lugre" in fx:
        s = fx["lugre"]
        g = s["Fc"] + (s["Fs"] - s["Fc"]) * np.exp(-(dq / s["vs"]) ** 2)
        dz = dq - s["sigma0"] * np.abs(dq) * z / g
        f += s["sigma0"] * z + s["sigma1"] * dz + s["sigma2"] * dq
    return np.concatenate([dq, accel(q, dq, m - f), dz, dta, dth, ddth])


def _replay(res, fx, dt=1e-3, accel=_arm_accel, substeps=SUBSTEPS):
    """The trajectory of the logged torque held over each sample, classical RK4."""
    h = dt / substeps
    n = res.q.shape[1]
    # z = 0, tau_a = 0, the motor where the link is (the spring unloaded)
    x = np.concatenate([res.q[0], res.dq[0], np.zeros(2 * n), res.q[0], res.dq[0]])
    qs = [x[:n].copy()]
    for k in range(res.t.size - 1):
        tau = res.tau[k]
        for _ in range(substeps):
            k1 = _rates(x, tau, fx, accel)
            k2 = _rates(x + h / 2 * k1, tau, fx, accel)
            k3 = _rates(x + h / 2 * k2, tau, fx, accel)
            k4 = _rates(x + h * k3, tau, fx, accel)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        qs.append(x[:n].copy())
    return np.array(qs)


def _run(effects=None, *, plant=None, controller="antsm", **kw):
    return tc.simulate(plant or tc.TwoLinkArm(), paper.controller(controller),
                       paper.trajectory(1), duration=DURATION, substeps=SUBSTEPS,
                       effects=effects, **kw)


STRIBECK = dict(Fs=8.0, Fc=3.0, vs=0.05, Fv=0.5, delta=2.0, smoothing=0.0)
LUGRE = dict(sigma0=2000.0, sigma1=20.0, sigma2=0.4, Fc=2.0, Fs=3.0, vs=0.01)
# A harmonic drive's order of magnitude: the joint's resonance near sqrt(K / B) = 200 rad/s.
ELASTIC = dict(stiffness=2000.0, damping=2.0, motor_inertia=0.05)
CASES = {
    "stribeck": (tc.PlantEffects(stribeck=STRIBECK), {"stribeck": STRIBECK}),
    "stribeck-tanh": (tc.PlantEffects(stribeck={**STRIBECK, "smoothing": 1e-3, "delta": 1.0}),
                      {"stribeck": {**STRIBECK, "smoothing": 1e-3, "delta": 1.0}}),
    "lugre": (tc.PlantEffects(lugre=LUGRE), {"lugre": LUGRE}),
    "lag": (tc.PlantEffects(actuator_bandwidth=[300.0, 500.0]),
            {"bandwidth": np.array([300.0, 500.0])}),
    "ripple": (tc.PlantEffects(torque_ripple=tc.TorqueRipple(0.2, [40.0, 25.0])),
               {"ripple": (0.2, np.array([40.0, 25.0]))}),
    "all": (tc.PlantEffects(stribeck=STRIBECK, lugre=LUGRE, actuator_bandwidth=400.0,
                            torque_ripple={"amplitude": 0.1, "periods": 30.0}),
            {"stribeck": STRIBECK, "lugre": LUGRE, "bandwidth": 400.0,
             "ripple": (0.1, 30.0)}),
    "elastic": (tc.PlantEffects(elastic_joint=ELASTIC),
                {"elastic": (ELASTIC["stiffness"], ELASTIC["damping"],
                             ELASTIC["motor_inertia"])}),
    # (with the 400 rad/s actuator lag of "all" as well, this ANTSM run diverges)
    "elastic-friction-ripple": (
        tc.PlantEffects(elastic_joint=tc.ElasticJoint(2000.0, [2.0, 1.0], 0.05), lugre=LUGRE,
                        torque_ripple={"amplitude": 0.1, "periods": 30.0}),
        {"elastic": (2000.0, np.array([2.0, 1.0]), 0.05), "lugre": LUGRE,
         "ripple": (0.1, 30.0)}),
}


@pytest.mark.parametrize("name", list(CASES))
def test_each_effect_matches_a_numpy_integration_of_its_equations(name):
    effects, fx = CASES[name]
    res = _run(effects)
    assert res.status == "ok"
    plain = _run()
    # The effect changes the run (by more than the tolerance below, by far)...
    assert np.abs(res.q - plain.q).max() > 1e-5
    # ... and the loop's trajectory is the replay's to round-off (1e-17 rad measured); the
    # plain sgn at a velocity reversal (joint 2 near 0.29 s) amplifies round-off to 4e-10 rad.
    atol = 1e-8 if name == "stribeck" else 1e-14
    np.testing.assert_allclose(res.q, _replay(res, fx), rtol=0, atol=atol)
    assert res.settings["effects"] == effects.to_dict()


def test_a_numba_user_plant_takes_the_effects():
    """A pendulum of the user's compiled functions (KIND_USER) with LuGre, lag and ripple."""
    from numba import njit

    @njit
    def mass_matrix(q, p):
        return np.array([[p[0] * p[1] * p[1]]])

    @njit
    def bias(q, dq, p):  # m l g cos q
        return np.array([p[0] * p[1] * p[2] * np.cos(q[0])])

    def accel(q, dq, u):
        return (u - 2.0 * 0.5 * 9.81 * np.cos(q)) / (2.0 * 0.5**2)

    pendulum = tc.plants.NumbaPlant(1, mass_matrix, bias, p=[2.0, 0.5, 9.81])
    lugre = dict(LUGRE, Fc=1.0, Fs=1.5)
    effects = tc.PlantEffects(lugre=lugre, actuator_bandwidth=300.0,
                              torque_ripple=tc.TorqueRipple(0.1, 12.0))
    res = tc.simulate(pendulum, tc.TDC(1, M_bar=0.5), tc.QuinticViaPoints([0.0, 1.0],
                      [[0.0], [0.5]]), duration=0.5, substeps=SUBSTEPS, effects=effects)
    assert res.ok
    fx = {"lugre": lugre, "bandwidth": 300.0, "ripple": (0.1, 12.0)}
    np.testing.assert_allclose(res.q, _replay(res, fx, accel=accel), rtol=0, atol=1e-14)


def test_the_encoder_rounds_what_the_controller_sees():
    counts = 2000
    res = _run(tc.PlantEffects(encoder_counts=counts))
    plain = _run()
    assert np.abs(res.tau - plain.tau).max() > 1e-3
    # The same law stepped in Python on the rounded true positions gives the logged torque.
    step = 2 * math.pi / counts
    ctrl = paper.controller("antsm")
    traj = paper.trajectory(1)
    ref = np.stack(traj.sample(res.t), axis=1)
    seen = step * np.floor(res.q / step + 0.5)
    ctrl.reset(seen[0])
    taus = np.array([ctrl.step(t, seen[k], None, ref[k]).copy() for k, t in enumerate(res.t)])
    np.testing.assert_allclose(taus, res.tau, rtol=1e-12, atol=1e-12)
    # The plant itself is not changed: the replay without effects follows it.
    np.testing.assert_allclose(res.q, _replay(res, {}), rtol=0, atol=1e-10)


def test_effects_off_give_todays_numbers_bit_for_bit():
    dist = tc.SineDisturbance(1.0, 2.0)
    noise = tc.MeasurementNoise(1e-3, "B")
    for kw in ({}, {"disturbance": dist, "noise": noise}, {"actuation_delay": 2}):
        a = _run(None, **kw)
        b = _run(tc.PlantEffects(), **kw)
        for name in ("q", "dq", "tau", "h", "h_hat", "K_hat", "s"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert "effects" not in a.settings and "effects" not in b.settings
        assert a.settings.keys() == b.settings.keys()


def test_stiction_at_zero_velocity_is_the_sign_of_zero_or_tanh():
    """sgn(0) = 0: at rest the Stribeck term adds nothing (a fixed-step integrator has no
    stuck phase); just off zero it is the breakaway torque Fs; with smoothing eps, Fs
    tanh(dq / eps)."""
    from tdcontrol.simulation import effects as FX

    def friction(eps, dq):
        flags, eff = FX.effects_kernel("t", tc.PlantEffects(stribeck=dict(
            Fs=2.0, Fc=1.0, vs=0.1, smoothing=eps)), 1)
        u, dz, dta, ddth = np.empty(1), np.empty(1), np.empty(1), np.empty(1)
        FX.effect_terms(flags, eff, np.zeros(1), np.array([dq]), np.zeros(1), np.zeros(1),
                        np.zeros(1), np.zeros(1), np.zeros(1), u, dz, dta, ddth)
        return -u[0]

    assert friction(0.0, 0.0) == 0.0
    assert friction(0.0, 1e-12) == pytest.approx(2.0, rel=1e-9)
    assert friction(0.0, -1e-12) == pytest.approx(-2.0, rel=1e-9)
    level = 1.0 + math.exp(-((1e-3 / 0.1) ** 2))  # Fc + (Fs - Fc) exp(-|dq / vs|^2)
    assert friction(1e-3, 1e-3) == pytest.approx(level * math.tanh(1.0), rel=1e-12)


def test_the_checks_name_the_parameter_value_and_range():
    cases = [
        (lambda: tc.Stribeck(Fs=1.0, Fc=1.0, vs=0.0), ParameterError, "Stribeck", "vs",
         "> 0"),
        (lambda: tc.Stribeck(Fs=-1.0, Fc=1.0, vs=0.1), ParameterError, "Stribeck", "Fs",
         ">= 0"),
        (lambda: tc.LuGre(0.0, 1.0, 0.0, 1.0, 2.0, 0.1), ParameterError, "LuGre", "sigma0",
         "> 0"),
        (lambda: tc.LuGre(1e3, 1.0, 0.0, 0.0, 2.0, 0.1), ParameterError, "LuGre", "Fc", "> 0"),
        (lambda: tc.TorqueRipple(1.0, 3.0), ParameterError, "TorqueRipple", "amplitude",
         "in [0, 1), got 1"),
        (lambda: tc.PlantEffects(encoder_counts=0), ParameterError, "PlantEffects",
         "encoder_counts", ">= 1"),
        (lambda: tc.PlantEffects(encoder_counts=10.5), ParameterError, "PlantEffects",
         "encoder_counts", "whole"),
        (lambda: tc.PlantEffects(actuator_bandwidth=-5.0), ParameterError, "PlantEffects",
         "actuator_bandwidth", "> 0"),
        (lambda: tc.PlantEffects(stribeck=3.0), ParameterTypeError, "PlantEffects",
         "stribeck", "Stribeck"),
        (lambda: tc.PlantEffects(actuator_bandwidth="fast"), ParameterTypeError,
         "PlantEffects", "actuator_bandwidth", "real number"),
        (lambda: tc.PlantEffects(actuator_bandwidth=[[1.0]]), ShapeError, "PlantEffects",
         "actuator_bandwidth", "shape"),
    ]
    for build, exc, owner, name, rule in cases:
        with pytest.raises(exc) as info:
            build()
        assert (info.value.owner, info.value.name) == (owner, name), info.value
        assert name in str(info.value) and rule in str(info.value), info.value
        assert "got" in str(info.value), info.value
    with pytest.raises(ParameterError, match="closest|unknown|Unknown|not a"):
        tc.PlantEffects(stribeck={"Fs": 1.0, "Fc": 1.0, "vs": 0.1, "fv": 1.0})
    with pytest.raises(ShapeError, match="actuator_bandwidth: expected a scalar or 2"):
        _run(tc.PlantEffects(actuator_bandwidth=[1.0, 2.0, 3.0]))
    with pytest.raises(ParameterTypeError, match="simulate.effects must be a PlantEffects"):
        _run({"encoder_counts": 100})
    with pytest.raises(ParameterError, match="simulate_batch.lanes='exact': plant effects"):
        simulate_batch(tc.TwoLinkArm(), paper.controller("antsm"), paper.trajectory(1),
                       duration=0.01, lanes="exact", effects=tc.PlantEffects(encoder_counts=64))


def test_plants_that_step_themselves_refuse_effects_and_accept_none():
    with pytest.raises(ParameterError, match="simulate.effects: encoder_counts, "
                                             "actuator_bandwidth not supported on PythonTwoLink"):
        _run(tc.PlantEffects(encoder_counts=64, actuator_bandwidth=100.0), plant=PythonTwoLink())
    assert _run(tc.PlantEffects(), plant=PythonTwoLink()).status == "ok"


@pytest.mark.robots
def test_mujoco_plants_take_effects():
    # per engine step (tests/simulation/test_effects_mujoco.py checks the numbers)
    pytest.importorskip("mujoco")
    from tdcontrol.plants import robots

    plant = robots.load("panda")
    ctrl = tc.TDC(plant.n, M_bar=0.1)
    traj = tc.PiecewiseLinear([0.0, 1.0], [plant.home, plant.home])
    res = tc.simulate(plant, ctrl, traj, duration=0.01, effects=tc.PlantEffects(lugre=LUGRE))
    assert res.ok and res.settings["effects"] == {"lugre": LUGRE}


def test_a_batch_with_effects_is_each_runs_simulate():
    effects = tc.PlantEffects(stribeck=STRIBECK, encoder_counts=4096, actuator_bandwidth=800.0)
    arms = [tc.TwoLinkArm(), tc.TwoLinkArm(payload=0.5, payload_time=0.1)]
    ctrl = paper.controller("antsm")
    batch = simulate_batch(arms, ctrl, paper.trajectory(1), duration=DURATION, series="all",
                           effects=effects)
    assert batch.settings["effects"] == effects.to_dict() and batch.settings["lanes"] is None
    for r, arm in enumerate(arms):
        res = _run(effects, plant=arm)
        for name in ("q", "tau", "h"):
            np.testing.assert_array_equal(batch.series[name][r], getattr(res, name))
        np.testing.assert_allclose(batch["rmse"][r], res.metrics()["rmse"], rtol=1e-12)
    # Off: the batch of today, in lanes or not.
    many = [tc.TwoLinkArm(m2=1.0 + 0.1 * i) for i in range(8)]
    a = simulate_batch(many, ctrl, paper.trajectory(1), duration=DURATION)
    b = simulate_batch(many, ctrl, paper.trajectory(1), duration=DURATION,
                       effects=tc.PlantEffects())
    np.testing.assert_array_equal(a["rmse"], b["rmse"])
    assert a.settings == {**b.settings, "threads": a.settings["threads"]}


def test_a_run_file_plant_effects_table():
    from tdcontrol import config

    doc = {"case": 1, "run": {"duration": DURATION},
           "plant": {"effects": {"encoder_counts": 4096, "actuator_bandwidth": 800.0,
                                 "stribeck": {"Fs": 8.0, "Fc": 3.0, "vs": 0.05}}}}
    cfg = config.from_document(doc)
    assert cfg.effects.active == ("stribeck", "encoder_counts", "actuator_bandwidth")
    res = cfg.run()
    ref = tc.simulate(cfg.plant, cfg.controller, cfg.trajectory, duration=DURATION,
                      disturbance=cfg.disturbance, noise=cfg.noise, seed=cfg.seed,
                      effects=tc.PlantEffects(encoder_counts=4096, actuator_bandwidth=800.0,
                                              stribeck=tc.Stribeck(8.0, 3.0, 0.05)))
    np.testing.assert_array_equal(res.q, ref.q)
    assert config.from_document({"case": 1}).effects is None
    with pytest.raises(ParameterError, match="encoder_count"):
        config.from_document({"case": 1, "plant": {"effects": {"encoder_count": 4096}}})
    with pytest.raises(ParameterError, match="LuGre.vs"):
        config.from_document({"case": 1, "plant": {"effects": {"lugre": {
            "sigma0": 1e3, "sigma1": 1.0, "sigma2": 0.0, "Fc": 1.0, "Fs": 2.0, "vs": -1.0}}}})
