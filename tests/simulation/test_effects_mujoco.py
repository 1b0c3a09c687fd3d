"""Plant effects on MuJoCo plants: each effect against an independent replay with the bindings'
own ``mj_step``, the compiled loop against the stepping loop, effects off bit for bit, the
plant's other paths (model-based controllers, the model's timestep), batches and run files.

The replay (:func:`_replay`) holds the torque the loop logged over each sample and steps a fresh
``MjData`` of the plant's model with ``mujoco.mj_step``, the effects' torque of every engine step
computed here in numpy from the scheme of docs/plant-effects.md (the state at the step's start,
``dq`` and the command held over the step, the actuator lag and the LuGre bristles solved
exactly over it), and compares the trajectory. :func:`test_the_step_formulas_are_exact` checks
that scheme against a fine numerical integration of one step."""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from test_mujoco_loop import _assert_same  # noqa: E402  (every signal, bit for bit)

import tdcontrol as tc  # noqa: E402
from tdcontrol.errors import ParameterError  # noqa: E402
from tdcontrol.plants.mujoco import MujocoPlant  # noqa: E402
from tdcontrol.simulation import effects as FX  # noqa: E402
from tdcontrol.simulation import mujoco_loop, simulate_batch  # noqa: E402

pytestmark = pytest.mark.robots

DT, SUBSTEPS, DURATION = 1e-3, 10, 0.3
H = DT / SUBSTEPS

# A planar two-link arm (hinges about -y, angles from the horizontal) with real link inertias,
# viscous damping of its own and no torque limit (the replay applies the logged torque as is).
ARM_XML = """
<mujoco model="fx_arm">
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="link1">
      <joint name="q1" type="hinge" axis="0 -1 0" damping="0.5"/>
      <inertial pos="0.5 0 0" mass="2" diaginertia="0.02 0.2 0.2"/>
      <body name="link2" pos="1 0 0">
        <joint name="q2" type="hinge" axis="0 -1 0" damping="0.3"/>
        <inertial pos="0.4 0 0" mass="1" diaginertia="0.01 0.06 0.06"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

STRIBECK = dict(Fs=2.0, Fc=1.0, vs=0.05, Fv=0.2, delta=2.0, smoothing=0.0)
LUGRE = dict(sigma0=2000.0, sigma1=20.0, sigma2=0.4, Fc=1.0, Fs=1.5, vs=0.01)
# Stiff bristles: sigma0 |dq| h / g reaches about 10 in a step (an explicit RK4 step on z
# would diverge); sigma1 + sigma2 > h sigma0 / 2 keeps the presliding spring damped.
STIFF = dict(sigma0=1e5, sigma1=300.0, sigma2=0.4, Fc=1.0, Fs=1.5, vs=0.01)
CASES = {
    "stribeck": dict(stribeck=STRIBECK),
    "stribeck-tanh": dict(stribeck={**STRIBECK, "smoothing": 1e-3, "delta": 1.0}),
    "lugre": dict(lugre=LUGRE),
    "lugre-stiff": dict(lugre=STIFF),
    "lag": dict(actuator_bandwidth=[2000.0, 800.0]),
    "ripple": dict(torque_ripple=dict(amplitude=0.2, periods=[40.0, 25.0])),
    "all": dict(stribeck=STRIBECK, lugre=LUGRE, actuator_bandwidth=2000.0,
                torque_ripple=dict(amplitude=0.1, periods=30.0), encoder_counts=1 << 14),
}


def _plant(**options) -> MujocoPlant:
    return MujocoPlant(ARM_XML, torque_limit=None, **options)


def _trajectory():
    return tc.QuinticViaPoints([0.0, 0.2, 0.4, 0.6], [[0.0, 0.0], [0.3, -0.25], [-0.05, 0.2],
                                                      [0.1, 0.05]])


# M_bar below half the arm's inertia (about 2.5 and 0.22 kg m^2 here): TDC with an actuator lag
# of 1 / omega_a near dt needs the margin (M_bar = (0.5, 0.1) oscillates with the lag).
M_BAR = np.array([0.2, 0.04])


def _controller():
    return tc.TDC(2, M_bar=M_BAR, dt=DT)


def _run(effects=None, *, plant=None, controller=None, **kw):
    kw.setdefault("substeps", SUBSTEPS)
    return tc.simulate(plant or _plant(), controller or _controller(), _trajectory(),
                       duration=DURATION, dt=DT, effects=effects, **kw)


# -- the reference: numpy torques, the bindings' mj_step -------------------------------------

def _per_joint(x, n=2):
    return np.broadcast_to(np.asarray(x, dtype=float), (n,))


def _torque(fx: dict, q, dq, tau, z, ta, h):
    """``(u, z, ta)``: the torque the effects let through over a step of ``h`` from ``(q, dq)``
    with the command ``tau`` held, and the states at the step's end (docs/plant-effects.md)."""
    m = tau.copy()
    if "actuator_bandwidth" in fx:
        x = _per_joint(fx["actuator_bandwidth"]) * h
        # tau_a(s) = tau + (ta - tau) exp(-w s): its mean over the step and its end value
        m = tau + (ta - tau) * (-np.expm1(-x) / x)
        ta = tau + (ta - tau) * np.exp(-x)
    if "torque_ripple" in fx:
        r = fx["torque_ripple"]
        m = m * (1.0 + _per_joint(r["amplitude"]) * np.sin(_per_joint(r["periods"]) * q))
    f = np.zeros_like(q)
    if "stribeck" in fx:
        s = {**dict(Fv=0.0, delta=2.0, smoothing=0.0), **fx["stribeck"]}
        sign = np.tanh(dq / s["smoothing"]) if s["smoothing"] > 0 else np.sign(dq)
        level = s["Fc"] + (s["Fs"] - s["Fc"]) * np.exp(-np.abs(dq / s["vs"]) ** s["delta"])
        f += level * sign + s["Fv"] * dq
    if "lugre" in fx:
        s = fx["lugre"]
        g = s["Fc"] + (s["Fs"] - s["Fc"]) * np.exp(-(dq / s["vs"]) ** 2)
        rate = s["sigma0"] * np.abs(dq) / g  # dz/dt = dq - rate z, dq held
        moving = rate > 0
        x = np.where(moving, rate * h, 1.0)
        z_ss = np.where(moving, g * np.sign(dq) / s["sigma0"], 0.0)
        z_end = np.where(moving, z_ss + (z - z_ss) * np.exp(-x), z + dq * h)
        z_mean = np.where(moving, z_ss + (z - z_ss) * (-np.expm1(-x) / x), z + dq * h / 2)
        f += s["sigma0"] * z_mean + s["sigma1"] * (z_end - z) / h + s["sigma2"] * dq
        z = z_end
    return m - f, z, ta


def _replay(res, plant, fx: dict, substeps=SUBSTEPS, h=H):
    """The run's logged torque held over each sample through ``mj_step`` on a fresh
    ``MjData`` of the plant's model, the effects' torque of every step from :func:`_torque`.
    Returns the positions [rad] and the acceleration at each sample's start [rad/s^2]."""
    model = plant.model
    assert model.opt.timestep == h
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = res.q[0], res.dq[0]
    n = res.q.shape[1]
    z, ta = np.zeros(n), np.zeros(n)
    qs, accel = [d.qpos.copy()], []
    for k in range(res.t.size - 1):
        tau = res.tau[k]
        for j in range(substeps):
            u, z, ta = _torque(fx, d.qpos.copy(), d.qvel.copy(), tau, z, ta, h)
            d.qfrc_applied[:] = u
            if j == 0:
                mujoco.mj_forward(model, d)
                accel.append(d.qacc.copy())
            mujoco.mj_step(model, d)
        qs.append(d.qpos.copy())
    return np.array(qs), np.array(accel)


@pytest.mark.parametrize("name", list(CASES))
def test_each_effect_matches_a_replay_with_the_bindings_mj_step(name):
    fx = CASES[name]
    effects = tc.PlantEffects(**fx)
    plant = _plant()
    res = _run(effects, plant=plant)
    assert res.ok and res.settings["loop"] == "engine"
    assert res.settings["effects"] == effects.to_dict()
    plain = _run()
    # The effect changes the run, by far more than the tolerance below...
    assert np.abs(res.q - plain.q).max() > 1e-4
    # ... and the loop's trajectory is the replay's (measured: 5e-16 rad and below)
    q, accel = _replay(res, plant, fx)
    np.testing.assert_allclose(res.q, q, rtol=0, atol=1e-9)
    # the logged h = tau - M_bar ddq from the engine's acceleration with the effects' torque
    # (measured: 1e-13 N m and below)
    h = res.tau[:-1] - accel @ np.diag(M_BAR)
    np.testing.assert_allclose(res.h[:-1], h, rtol=0, atol=1e-9)
    assert np.all(np.isfinite(res.h))


def test_the_encoder_rounds_what_the_controller_sees():
    counts = 2000
    res = _run(tc.PlantEffects(encoder_counts=counts))
    plain = _run()
    assert np.abs(res.tau - plain.tau).max() > 1e-3
    # The same law stepped in Python on the rounded true positions gives the logged torque.
    step = 2 * math.pi / counts
    seen = step * np.floor(res.q / step + 0.5)
    ctrl = _controller()
    ref = np.stack(_trajectory().sample(res.t), axis=1)
    ctrl.reset(seen[0])
    taus = np.array([ctrl.step(t, seen[k], None, ref[k]).copy() for k, t in enumerate(res.t)])
    np.testing.assert_allclose(taus, res.tau, rtol=1e-12, atol=1e-12)
    # The plant itself is not changed: the replay without effects follows it.
    plant = _plant()
    res = _run(tc.PlantEffects(encoder_counts=counts), plant=plant)
    np.testing.assert_allclose(res.q, _replay(res, plant, {})[0], rtol=0, atol=1e-12)




def test_effects_off_give_todays_numbers_bit_for_bit():
    noise = tc.MeasurementNoise(2e-4, "B")
    dist = tc.SineDisturbance(1.0, 2.0)
    for kw in ({}, {"disturbance": dist, "noise": noise, "measurement_delay": 2,
                    "actuation_delay": 1}):
        a = _run(None, **kw)
        b = _run(tc.PlantEffects(), **kw)
        assert a.settings["loop"] == b.settings["loop"] == "engine"
        _assert_same(a, b)
        assert "effects" not in a.settings and a.settings.keys() == b.settings.keys()


def test_the_stepping_loop_gives_the_compiled_loops_bits(monkeypatch):
    # Every input of the loop (noise through the differences, both delays, the disturbance's
    # table) with every effect on: the compiled loop and MujocoPlant.advance(effects=...).
    effects = tc.PlantEffects(**CASES["all"])
    kw = dict(noise=tc.MeasurementNoise(2e-4, "B"), seed=4, measurement_delay=2,
              actuation_delay=1, disturbance=tc.SineDisturbance(0.5, 3.0))
    plants = _plant(), _plant()
    ours = _run(effects, plant=plants[0], **kw)
    with monkeypatch.context() as patch:
        patch.setattr(mujoco_loop, "engine_handles", lambda *args: None)
        theirs = _run(effects, plant=plants[1], **kw)
    assert (ours.settings["loop"], theirs.settings["loop"]) == ("engine", "python")
    assert ours.ok
    _assert_same(ours, theirs)
    assert np.array_equal(plants[0].start_accel, plants[1].start_accel)
    assert plants[0].time == plants[1].time == pytest.approx(DURATION)


def test_the_compiled_loop_in_pieces_carries_the_effects_states():
    # A progress display runs the loop in pieces of 100 samples: z and tau_a carry over.
    effects = tc.PlantEffects(lugre=LUGRE, actuator_bandwidth=800.0)
    whole = _run(effects)
    calls = []
    pieces = _run(effects, progress=lambda done, total: calls.append(done))
    assert calls[:3] == [0, 100, 200]
    _assert_same(whole, pieces)


def test_a_model_based_controller_and_the_models_timestep_take_the_effects():
    fx = CASES["all"]
    effects = tc.PlantEffects(**fx)
    # Computed torque (the stepping loop: its model is evaluated in Python).
    plant = _plant()
    ctrl = tc.ComputedTorque(_plant(), kp=[400.0, 400.0], kd=[40.0, 40.0], dt=DT)
    res = _run(effects, plant=plant, controller=ctrl)
    assert res.ok and res.settings["loop"] == "python"
    np.testing.assert_allclose(res.q, _replay(res, plant, fx)[0], rtol=0, atol=1e-9)
    # The model's own timestep (4 engine steps per sample here, not the loop's substeps).
    plant = _plant(timestep="model")
    plant.model.opt.timestep = DT / 4
    res = _run(effects, plant=plant)
    assert res.ok and res.settings["loop"] == "python"
    np.testing.assert_allclose(res.q, _replay(res, plant, fx, substeps=4, h=DT / 4)[0],
                               rtol=0, atol=1e-9)


def test_a_batch_on_mujoco_plants_is_each_runs_simulate():
    effects = tc.PlantEffects(stribeck=STRIBECK, actuator_bandwidth=800.0, encoder_counts=4096)
    plants = [_plant(), _plant(mass_scale=1.2)]
    batch = simulate_batch(plants, _controller(), _trajectory(), duration=DURATION, dt=DT,
                           series="all", effects=effects)
    assert batch.settings["effects"] == effects.to_dict()
    for r, options in enumerate(({}, {"mass_scale": 1.2})):
        res = _run(effects, plant=_plant(**options))
        for name in ("q", "tau", "h"):
            np.testing.assert_array_equal(batch.series[name][r], getattr(res, name))


def test_a_run_file_takes_plant_effects_on_a_mujoco_model(tmp_path):
    from tdcontrol import config

    (tmp_path / "arm.xml").write_text(ARM_XML)
    table = {"encoder_counts": 4096, "actuator_bandwidth": 800.0,
             "lugre": {k: float(x) for k, x in LUGRE.items()}}
    doc = {"run": {"duration": 0.05},
           "controller": {"name": "tdc", "M_bar": M_BAR.tolist()},
           "plant": {"kind": "mujoco", "file": "arm.xml", "timestep": "substeps",
                     "torque_limit": 200.0, "effects": table},
           "trajectory": {"kind": "quintic", "times": [0.0, 0.5],
                          "points": [[0.0, 0.0], [0.5, -0.4]]}}
    cfg = config.from_document(doc, base_dir=tmp_path)
    res = cfg.run()
    assert res.ok and res.settings["effects"] == tc.PlantEffects(**table).to_dict()
    assert res.settings["loop"] == "engine"
    plain = config.from_document({**doc, "plant": {k: x for k, x in doc["plant"].items()
                                                   if k != "effects"}},
                                 base_dir=tmp_path).run()
    assert np.abs(res.q - plain.q).max() > 1e-5
    direct = tc.simulate(cfg.plant, cfg.controller, cfg.trajectory, duration=0.05,
                         disturbance=cfg.disturbance, noise=cfg.noise, seed=cfg.seed,
                         effects=tc.PlantEffects(**table))
    np.testing.assert_array_equal(res.q, direct.q)


def test_task_space_controllers_take_them_on_mujoco_and_not_on_the_analytic_arm():
    from tdcontrol.cartesian import JointImage
    from tdcontrol.controllers.registry import build_task_space

    fx = dict(lugre=LUGRE, actuator_bandwidth=2000.0)
    effects = tc.PlantEffects(**fx)
    plant = _plant()
    kin = plant.kinematics(body="link2", offset=(0.8, 0.0, 0.0))
    ctrl = build_task_space("tdc", kin, dt=DT, M_bar=M_BAR, L=DT)
    traj = JointImage(_trajectory(), kin)
    q0 = _trajectory().sample(0.0)[0]
    res = tc.simulate(plant, ctrl, traj, duration=0.1, dt=DT, substeps=SUBSTEPS, q0=q0,
                      effects=effects)
    assert res.ok and res.settings["loop"] == "python"
    plain = tc.simulate(_plant(), ctrl, traj, duration=0.1, dt=DT, substeps=SUBSTEPS, q0=q0)
    assert np.abs(res.q - plain.q).max() > 1e-5
    np.testing.assert_allclose(res.q, _replay(res, plant, fx)[0], rtol=0, atol=1e-9)
    # The analytic arm's stepping loop (a task-space run) does not apply them: refused.
    arm = tc.TwoLinkArm()
    ctrl = build_task_space("tdc", arm.kinematics(), dt=DT, M_bar=M_BAR, L=DT)
    with pytest.raises(ParameterError, match="encoder_counts not supported on TwoLinkArm"):
        tc.simulate(arm, ctrl, JointImage(_trajectory(), arm.kinematics()), duration=0.01,
                    q0=q0, effects=tc.PlantEffects(encoder_counts=64))


def test_the_elastic_joint_is_refused_on_mujoco_by_name():
    """The two-mass joint needs a motor body the model does not have: refused, not ignored."""
    effects = tc.PlantEffects(elastic_joint=dict(stiffness=2000.0, damping=20.0,
                                                 motor_inertia=0.05), encoder_counts=4096)
    with pytest.raises(ParameterError, match="elastic_joint not supported on MujocoPlant"):
        _run(effects)


# -- the step's formulas ---------------------------------------------------------------------

def _fine_step(fx: dict, q, dq, tau, z, ta, h, n=4000):
    """The effects' torque averaged over a step (its impulse / h) and the states at its end,
    by n classical RK4 steps of dz/dt, dtau_a/dt with dq, q and tau held, and Simpson's rule
    for the mean of the torque."""
    lug = fx.get("lugre")
    w = fx.get("actuator_bandwidth")

    def rates(x):
        zz, tt = x
        dz = 0.0
        if lug:
            g = lug["Fc"] + (lug["Fs"] - lug["Fc"]) * math.exp(-(dq / lug["vs"]) ** 2)
            dz = dq - lug["sigma0"] * abs(dq) * zz / g
        return np.array([dz, 0.0 if w is None else w * (tau - tt)])

    def torque(x):
        zz, tt = x
        m = tt if w is not None else tau
        if lug:
            dz = rates(x)[0]
            m -= lug["sigma0"] * zz + lug["sigma1"] * dz + lug["sigma2"] * dq
        return m

    s = h / n
    x = np.array([z, ta])
    values = [torque(x)]
    for _ in range(n):
        k1 = rates(x)
        k2 = rates(x + s / 2 * k1)
        k3 = rates(x + s / 2 * k2)
        k4 = rates(x + s * k3)
        x = x + s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        values.append(torque(x))
    v = np.array(values)
    mean = (v[0] + v[-1] + 4 * v[1:-1:2].sum() + 2 * v[2:-1:2].sum()) / (3 * n)
    return mean, x[0], x[1]


@pytest.mark.parametrize("dq", [0.0, 1e-9, 3e-4, -0.02, 0.5, -4.0])
def test_the_step_formulas_are_exact(dq):
    """engine_terms against a fine integration of one step, dq held: the mean torque (the
    impulse of the step) and the states at its end, from sigma0 |dq| h / g = 0 to about 30."""
    h = 1e-4
    for lugre in (LUGRE, STIFF):
        fx = {"lugre": lugre, "actuator_bandwidth": 3000.0}
        flags, eff = FX.effects_kernel("t", tc.PlantEffects(**fx), 1)
        z0, ta0, tau = 0.4 * lugre["Fs"] / lugre["sigma0"] * np.sign(-dq or 1.0), 1.5, 4.0
        state = np.array([[z0], [ta0]])
        u = np.zeros(1)
        FX.engine_terms(flags, eff, h, np.zeros(1), np.array([dq]), np.array([tau]), state, u,
                        True)
        mean, z1, ta1 = _fine_step(fx, 0.0, dq, tau, z0, ta0, h)
        scale = lugre["Fs"] / lugre["sigma0"]
        assert abs(state[0, 0] - z1) <= 1e-9 * scale, (lugre, dq)
        assert abs(state[1, 0] - ta1) <= 1e-10
        assert abs(u[0] - mean) <= 1e-7 * (abs(mean) + lugre["Fs"]), (lugre, dq, u[0], mean)
        # the numpy torque of the replay is the same
        u_np, z_np, ta_np = _torque(fx, np.zeros(1), np.array([dq]), np.array([tau]),
                                    np.array([z0]), np.array([ta0]), h)
        assert abs(u_np[0] - u[0]) <= 1e-12 * (abs(u[0]) + lugre["Fs"])
        assert abs(z_np[0] - state[0, 0]) <= 1e-15 * scale * 10
