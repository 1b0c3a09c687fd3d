"""MujocoPlant: engine dynamics against the analytic 2-DOF arm, friction, payload, copies."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from tdcontrol.errors import ParameterError, ParameterTypeError, ShapeError  # noqa: E402
from tdcontrol.plants.mujoco import MujocoPlant, prepare_urdf  # noqa: E402
from tdcontrol.plants.two_link import TwoLinkArm  # noqa: E402

pytestmark = pytest.mark.robots

# The paper's 2-DOF arm: point masses m1 = m2 = 1 kg at the tips of links l1 = 1 m and
# l2 = 0.8 m, angles from the horizontal (x axis), gravity 9.8 m/s^2 along -z in the x-z plane
# of motion. The hinge axis is -y so that a positive angle lifts the link towards +z, as in
# TwoLinkArm. MuJoCo rejects a moving body without rotational inertia, so each point mass gets
# 1e-12 kg m^2 about its centre: that adds at most 2e-12 kg m^2 to M (well below the 1e-9
# tolerance) and nothing to the bias forces (planar rotation about a principal axis has no
# gyroscopic term, and gravity acts at the centre of mass).
TWO_LINK_MJCF = """
<mujoco model="two_link">
  <option gravity="0 0 -9.8"/>
  <worldbody>
    <body name="link1">
      <joint name="q1" type="hinge" axis="0 -1 0"/>
      <inertial pos="1 0 0" mass="1" diaginertia="1e-12 1e-12 1e-12"/>
      <body name="link2" pos="1 0 0">
        <joint name="q2" type="hinge" axis="0 -1 0"/>
        <inertial pos="0.8 0 0" mass="1" diaginertia="1e-12 1e-12 1e-12"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

# A small URDF with an effort limit, damping, friction and a gripper-like prismatic joint.
SMALL_URDF = """<?xml version="1.0"?>
<robot name="small">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0.5 0 0"/><mass value="2"/>
      <inertia ixx="0.01" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://nowhere/arm.stl"/></geometry></visual>
    <collision><geometry><mesh filename="package://nowhere/arm.stl"/></geometry></collision>
  </link>
  <link name="finger">
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/>
      <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="flange"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit effort="30" lower="-2" upper="2" velocity="2"/>
    <dynamics damping="0.2" friction="0.4"/>
  </joint>
  <joint name="grip" type="prismatic">
    <parent link="arm"/><child link="finger"/><origin xyz="1 0 0"/><axis xyz="1 0 0"/>
    <limit effort="10" lower="0" upper="0.04" velocity="0.1"/>
  </joint>
  <joint name="to_flange" type="fixed">
    <parent link="arm"/><child link="flange"/><origin xyz="1 0 0"/>
  </joint>
</robot>
"""


def _two_link(**options) -> MujocoPlant:
    return MujocoPlant(TWO_LINK_MJCF, **options)


def _rk4_step(f, x, h):
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _arm_rhs(arm, tau):
    def f(x):
        return np.concatenate([x[2:], arm.accel(0.0, x[:2], x[2:], tau)])
    return f


@pytest.fixture(scope="module")
def two_link():
    return _two_link()


@pytest.fixture(scope="module")
def arm():
    return TwoLinkArm(Fv=0.0, Fc=0.0)


# ------------------------------------------------------------------------------------------
# 2-DOF cross-check


def test_two_link_structure(two_link):
    assert two_link.n == 2
    assert two_link.joint_names == ("q1", "q2")
    assert two_link.torque_limit is None
    assert two_link.integrator == "RK4"
    np.testing.assert_array_equal(two_link.friction(np.array([0.3, -2.0])), 0.0)


def test_two_link_mass_matrix_and_bias_match_analytic(two_link, arm):
    rng = np.random.default_rng(7)
    for _ in range(100):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.uniform(-4.0, 4.0, 2)
        np.testing.assert_allclose(two_link.mass_matrix(q), arm.mass_matrix(q), rtol=0,
                                   atol=1e-9)
        np.testing.assert_allclose(two_link.bias(q, dq), arm.bias(q, dq), rtol=0, atol=1e-9)
        np.testing.assert_allclose(two_link.gravity(q), arm.gravity(q), rtol=0, atol=1e-9)


def test_two_link_pd_closed_loop_matches_numpy_rk4(arm):
    # A PD law without gravity compensation, sampled every 1 ms and held in between, run on
    # both plants from the same state for 1 s. Both integrate with classical RK4 at the same
    # step and zero-order-held torque, so they differ only by rounding and the 1e-12 kg m^2
    # point-mass inertias: observed ~1e-13 rad.
    qd = np.array([0.6, -0.4])
    kp, kd, dt = 60.0, 12.0, 1e-3
    for substeps in (1, 4):
        plant = _two_link()
        plant.reset(np.zeros(2), np.zeros(2))
        x = np.zeros(4)
        worst = 0.0
        q, dq = plant.q, plant.dq
        for k in range(1000):
            tau_engine = kp * (qd - q) - kd * dq
            tau_ref = kp * (qd - x[:2]) - kd * x[2:]
            q, dq = plant.advance(k * dt, tau_engine, dt, substeps, None)
            for _ in range(substeps):
                x = _rk4_step(_arm_rhs(arm, tau_ref), x, dt / substeps)
            worst = max(worst, float(np.max(np.abs(q - x[:2]))), float(np.max(np.abs(dq - x[2:]))))
        assert worst < 1e-9
        assert abs(x[0]) > 0.1  # it moved


def test_two_link_open_loop_constant_torque_matches_numpy_rk4(arm):
    # A free swing under constant torque (about 2 rad in 1 s); the double pendulum amplifies
    # rounding, yet the two agree to ~3e-12 rad.
    plant = _two_link()
    plant.reset(np.zeros(2))
    tau = np.array([5.0, 1.0])
    x = np.zeros(4)
    worst = 0.0
    for k in range(1000):
        q, dq = plant.advance(k * 1e-3, tau, 1e-3, 1, None)
        x = _rk4_step(_arm_rhs(arm, tau), x, 1e-3)
        worst = max(worst, float(np.max(np.abs(q - x[:2]))))
    assert abs(q[0]) > 1.0
    assert worst < 1e-8


def test_implicitfast_is_first_order(arm):
    # implicitfast is a first-order method: against the RK4 reference its error over the PD run
    # shrinks about tenfold with a tenfold smaller step (this is why RK4 is the default).
    qd = np.array([0.6, -0.4])
    ref, x = [], np.zeros(4)
    for _ in range(300):
        tau_ref = 60 * (qd - x[:2]) - 12 * x[2:]
        for _ in range(10):
            x = _rk4_step(_arm_rhs(arm, tau_ref), x, 1e-4)
        ref.append(x[:2])
    errors = []
    for substeps in (1, 10):
        plant = _two_link(integrator="implicitfast")
        plant.reset(np.zeros(2))
        q, dq = plant.q, plant.dq
        worst = 0.0
        for k in range(300):
            q, dq = plant.advance(k * 1e-3, 60 * (qd - q) - 12 * dq, 1e-3, substeps)
            worst = max(worst, float(np.max(np.abs(q - ref[k]))))
        errors.append(worst)
    assert errors[0] > 1e-5
    assert 5.0 < errors[0] / errors[1] < 20.0


# ------------------------------------------------------------------------------------------
# friction


@pytest.fixture(scope="module")
def rough():
    """The small URDF arm with extra friction."""
    return MujocoPlant(SMALL_URDF, lock="grip", damping=0.3, frictionloss=1.1)


def test_friction_model_values_plus_extra(rough):
    np.testing.assert_allclose(rough.model_damping, [0.2])
    np.testing.assert_allclose(rough.model_frictionloss, [0.4])
    np.testing.assert_allclose(rough.damping, [0.5])
    np.testing.assert_allclose(rough.frictionloss, [1.5])
    np.testing.assert_allclose(rough.friction(np.array([2.0])), [0.5 * 2.0 + 1.5])
    np.testing.assert_allclose(rough.friction(np.array([-0.1])), [-0.05 - 1.5])
    np.testing.assert_array_equal(rough.friction(np.zeros(1)), [0.0])


def test_engine_friction_equals_friction_model_while_sliding():
    # A Panda-like 7-joint arm is not needed: the engine's friction-loss force is exactly
    # Fc sgn(dq) whenever the joint slides, so the engine's forward dynamics equal eq. (1) with
    # friction() to rounding.
    plant = MujocoPlant(SMALL_URDF, lock="grip", damping=0.3, frictionloss=1.1)
    plant.reset(np.zeros(1))
    plant.advance(0.0, np.zeros(1), 1e-3, 10)  # sets the engine step used by the constraint
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(-2, 2, 1)
        dq = rng.choice([-1.0, 1.0], 1) * rng.uniform(0.2, 3.0, 1)
        tau = plant.bias(q, dq) + rng.normal(0.0, 2.0, 1)
        np.testing.assert_allclose(plant.engine_accel(0.0, q, dq, tau),
                                   plant.accel(0.0, q, dq, tau), rtol=1e-9, atol=1e-9)


def test_engine_friction_sticks_at_rest():
    # At rest the friction-loss constraint holds a small unbalanced torque (|.| < Fc) instead of
    # letting the arm start: the stick band that friction() = Fc sgn(0) = 0 does not model.
    plant = MujocoPlant(SMALL_URDF, lock="grip", frictionloss=1.0)
    q = np.array([0.3])
    tau = plant.gravity(q) + 0.8
    plant.reset(q)
    for k in range(200):
        plant.advance(k * 1e-3, tau, 1e-3, 10)
    assert abs(plant.q[0] - 0.3) < 1e-3
    free = MujocoPlant(SMALL_URDF, lock="grip", friction_scale=0.0)
    free.reset(q)
    for k in range(200):
        free.advance(k * 1e-3, tau, 1e-3, 10)
    assert free.q[0] - 0.3 > 0.01


# ------------------------------------------------------------------------------------------
# URDF import, locking, torque limit


def test_urdf_import_locks_joint_and_reads_limits(rough):
    assert rough.n == 1
    assert rough.joint_names == ("j1",)
    np.testing.assert_allclose(rough.torque_limit, [30.0])
    np.testing.assert_allclose(rough.joint_limits, [[-2.0, 2.0]])
    # The locked finger keeps its mass: 2 kg + 0.1 kg.
    assert rough.model.body_mass.sum() == pytest.approx(2.1)


def test_prepare_urdf_strips_geometry():
    text = prepare_urdf(SMALL_URDF)
    assert "mesh" not in text
    assert 'fusestatic="false"' in text


def test_torque_is_clipped(rough):
    plant = rough.copy()
    plant.reset(np.zeros(1))
    plant.advance(0.0, np.array([1e4]), 1e-3, 2)
    np.testing.assert_array_equal(plant.applied_torque, [30.0])
    np.testing.assert_array_equal(plant.clip(np.array([-99.0])), [-30.0])
    unlimited = rough.copy(torque_limit=None)
    assert unlimited.torque_limit is None
    custom = rough.copy(torque_limit=5.0)
    np.testing.assert_array_equal(custom.torque_limit, [5.0])


def test_from_file_mjcf_and_urdf(tmp_path):
    mjcf = tmp_path / "two_link.xml"
    mjcf.write_text(TWO_LINK_MJCF)
    plant = MujocoPlant.from_file(mjcf)
    assert plant.n == 2
    urdf = tmp_path / "small.urdf"
    urdf.write_text(SMALL_URDF)
    plant = MujocoPlant.from_file(urdf, lock=["grip"])
    assert plant.n == 1
    assert plant.flange == "arm"
    with pytest.raises(ParameterError, match="must be an existing file"):
        MujocoPlant.from_file(tmp_path / "missing.urdf")


def test_mjcf_motor_ctrlrange_is_the_torque_limit_and_actuators_are_off():
    xml = TWO_LINK_MJCF.replace(
        "</mujoco>",
        '<actuator><motor joint="q1" gear="2" ctrlrange="-5 5"/>'
        '<position joint="q2" kp="1000"/></actuator></mujoco>')
    plant = MujocoPlant(xml)
    np.testing.assert_allclose(plant.torque_limit, [10.0, np.inf])
    # The position servo would hold q2 at 0; with actuation off the arm falls freely.
    plant.reset(np.zeros(2))
    q, _ = plant.advance(0.0, np.zeros(2), 0.1, 100)
    assert q[0] < -0.01 and abs(q[1]) > 1e-4


def test_bad_names_suggest_closest():
    with pytest.raises(ParameterError, match="did you mean 'grip'"):
        MujocoPlant(SMALL_URDF, lock="gripp")
    with pytest.raises(ParameterError, match="did you mean 'flange'"):
        MujocoPlant(SMALL_URDF, lock="grip", flange="flang")
    with pytest.raises(ParameterError, match="MujocoPlant.integrator must be one of"):
        _two_link(integrator="euler")


def test_free_joint_rejected():
    xml = ('<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody>'
           '</mujoco>')
    with pytest.raises(ParameterError, match="fixed-base"):
        MujocoPlant(xml)


def test_parameter_validation(two_link):
    with pytest.raises(ParameterError, match=r"MujocoPlant.damping must be >= 0"):
        _two_link(damping=-1.0)
    with pytest.raises(ShapeError, match="MujocoPlant.frictionloss"):
        _two_link(frictionloss=[1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match="MujocoPlant.payload_mass must be >= 0"):
        _two_link(payload_mass=-2.0)
    with pytest.raises(ParameterError, match="MujocoPlant.mass_scale must be > 0"):
        _two_link(mass_scale=0.0)
    with pytest.raises(ParameterTypeError):
        _two_link(contacts="yes")
    plant = _two_link()
    with pytest.raises(ShapeError, match="MujocoPlant.tau"):
        plant.advance(0.0, np.zeros(3), 1e-3, 1)
    with pytest.raises(ParameterError, match="MujocoPlant.dt must be > 0"):
        plant.advance(0.0, np.zeros(2), 0.0, 1)
    with pytest.raises(ParameterError, match="MujocoPlant.substeps"):
        plant.advance(0.0, np.zeros(2), 1e-3, 0)
    with pytest.raises(ShapeError, match="MujocoPlant.disturbance"):
        plant.advance(0.0, np.zeros(2), 1e-3, 1, lambda t: np.zeros(3))
    with pytest.raises(ShapeError, match="MujocoPlant.q"):
        plant.mass_matrix(np.zeros(3))


# ------------------------------------------------------------------------------------------
# simulation: disturbance, scratch data, reset, payload, copies


def test_disturbance_is_subtracted():
    a, b = _two_link(), _two_link()
    a.reset(np.array([0.2, 0.1]))
    b.reset(np.array([0.2, 0.1]))
    tau = np.array([12.0, 3.0])

    def dist(t):
        return np.array([2.0 + t, -1.0])

    times = []

    def recording(t):
        times.append(t)
        return dist(t)

    for k in range(20):
        t = k * 1e-3
        qa, dqa = a.advance(t, tau, 1e-3, 4, recording)
        # The same as applying tau - tau_d directly, one engine step at a time.
        for j in range(4):
            qb, dqb = b.advance(t + j * 2.5e-4, tau - dist(t + j * 2.5e-4), 2.5e-4, 1)
    np.testing.assert_allclose(qa, qb, rtol=0, atol=1e-14)
    np.testing.assert_allclose(dqa, dqb, rtol=0, atol=1e-14)
    np.testing.assert_allclose(times[:4], [0.0, 2.5e-4, 5e-4, 7.5e-4])


def test_dynamics_queries_do_not_disturb_state():
    plant = _two_link()
    plant.reset(np.array([0.3, -0.2]), np.array([0.1, 0.0]))
    plant.advance(0.0, np.array([1.0, 2.0]), 1e-3, 2)
    q, dq, qacc = plant.q, plant.dq, plant.data.qacc.copy()
    plant.mass_matrix(np.array([1.0, 1.0]))
    plant.bias(np.array([-1.0, 2.0]), np.array([3.0, 3.0]))
    plant.engine_accel(0.0, np.zeros(2), np.ones(2), np.ones(2))
    np.testing.assert_array_equal(plant.q, q)
    np.testing.assert_array_equal(plant.dq, dq)
    np.testing.assert_array_equal(plant.data.qacc, qacc)
    # ...so continuing gives the same result as a plant that was never queried.
    other = _two_link()
    other.reset(np.array([0.3, -0.2]), np.array([0.1, 0.0]))
    other.advance(0.0, np.array([1.0, 2.0]), 1e-3, 2)
    np.testing.assert_array_equal(plant.advance(1e-3, np.ones(2), 1e-3, 2)[0],
                                  other.advance(1e-3, np.ones(2), 1e-3, 2)[0])


def test_reset_and_time():
    plant = _two_link()
    plant.reset(np.array([0.5, 0.5]), np.array([1.0, -1.0]))
    np.testing.assert_array_equal(plant.q, [0.5, 0.5])
    np.testing.assert_array_equal(plant.dq, [1.0, -1.0])
    plant.advance(0.25, np.zeros(2), 0.01, 3)
    assert plant.time == pytest.approx(0.26)
    with pytest.raises(ShapeError, match="MujocoPlant.q0"):
        plant.reset(np.zeros(5))


def test_payload_changes_M_only_after_payload_time():
    mass, t_on = 0.7, 0.2
    offset = np.array([0.1, 0.0, 0.05])
    plant = _two_link(flange="link2", payload_mass=mass, payload_time=t_on,
                      payload_offset=offset)
    bare = _two_link()
    q = np.array([0.4, -1.1])
    np.testing.assert_array_equal(plant.mass_matrix(q, t=0.0), bare.mass_matrix(q))
    np.testing.assert_array_equal(plant.mass_matrix(q, t=t_on - 1e-9), bare.mass_matrix(q))
    assert not plant.payload_on(t_on - 1e-9) and plant.payload_on(t_on)
    # After t_on the payload is a point mass at `offset` in link2's frame: dM = m Jp^T Jp.
    m, d = bare.model, mujoco.MjData(bare.model)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    jacp = np.zeros((3, 2))
    point = d.xpos[m.body("link2").id] + d.xmat[m.body("link2").id].reshape(3, 3) @ offset
    mujoco.mj_jac(m, d, jacp, None, point, m.body("link2").id)
    expected = bare.mass_matrix(q) + mass * jacp.T @ jacp
    np.testing.assert_allclose(plant.mass_matrix(q, t=t_on), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.mass_matrix(q), expected, rtol=0, atol=1e-12)
    # The gravity load grows by m g times the horizontal lever arm of the payload.
    lever = jacp[2]  # d(z of the payload)/dq
    np.testing.assert_allclose(plant.gravity(q, t=1.0) - bare.gravity(q),
                               mass * 9.8 * lever, rtol=0, atol=1e-12)


def test_payload_in_simulation_acts_from_payload_time_on():
    # Gravity compensation computed without the payload holds the arm exactly until the payload
    # arrives, after which the arm sags.
    plant = _two_link(payload_mass=0.5, payload_time=0.3)
    q0 = np.array([0.2, 0.4])
    plant.reset(q0)
    dt = 1e-3
    q = q0
    devs = []
    for k in range(500):
        tau = plant.bias(q, plant.dq, t=0.0)
        q, _ = plant.advance(k * dt, tau, dt, 4)
        devs.append(float(np.max(np.abs(q - q0))))
    devs = np.array(devs)
    assert devs[:299].max() < 1e-10
    assert devs[-1] > 1e-3


def test_copy_is_independent(two_link):
    a = two_link.copy()
    b = two_link.copy()
    a.reset(np.array([1.0, 0.0]))
    b.reset(np.array([0.0, 0.0]))
    a.advance(0.0, np.zeros(2), 0.05, 10)
    np.testing.assert_array_equal(b.q, [0.0, 0.0])
    assert a.model is not b.model
    with pytest.raises(ParameterError, match="did you mean 'damping'"):
        two_link.copy(dampin=1.0)


def test_nominal_scales_masses_and_friction_and_drops_payload():
    plant = MujocoPlant(SMALL_URDF, lock="grip", damping=0.3, frictionloss=0.6,
                        payload_mass=1.0, payload_time=0.0)
    nom = plant.nominal(mass_scale=0.5, friction_scale=0.5)
    bare = plant.copy(payload_mass=0.0)
    q = np.array([0.7])
    np.testing.assert_allclose(nom.mass_matrix(q), 0.5 * bare.mass_matrix(q), rtol=1e-14)
    np.testing.assert_allclose(nom.gravity(q), 0.5 * bare.gravity(q), rtol=1e-14)
    np.testing.assert_allclose(nom.damping, 0.5 * plant.damping)
    np.testing.assert_allclose(nom.frictionloss, 0.5 * plant.frictionloss)
    assert nom.payload_mass == 0.0
    assert plant.mass_matrix(q)[0, 0] > bare.mass_matrix(q)[0, 0]
    exact = plant.nominal()
    np.testing.assert_allclose(exact.mass_matrix(q), bare.mass_matrix(q), rtol=1e-14)


# ------------------------------------------------------------------------------------------
# fast stepping paths

@pytest.mark.parametrize("integrator", ["RK4", "Euler", "implicitfast"])
def test_advance_paths_agree_bit_for_bit(integrator):
    """A disturbance given as rows, given as a callable, and none at all (one mj_step call with
    nstep) all give the state of plain mj_step, one engine step at a time."""
    rows_plant, call_plant, none_plant = (_two_link(integrator=integrator, frictionloss=0.3)
                                          for _ in range(3))
    m = rows_plant.model
    bare = mujoco.MjData(m)
    q0 = np.array([0.2, -0.3])
    for p in (rows_plant, call_plant, none_plant):
        p.reset(q0, np.array([0.5, -0.2]))
    bare.qpos[:], bare.qvel[:] = q0, [0.5, -0.2]
    tau = np.array([4.0, -1.5])
    substeps, dt = 5, 1e-3
    h = dt / substeps

    def dist(t):
        return np.array([np.sin(7.0 * t), 0.5 * np.cos(3.0 * t)])

    for k in range(30):
        t = k * dt
        rows = np.array([dist(t + j * h) for j in range(substeps)])
        qr, dqr = rows_plant.advance(t, tau, dt, substeps, rows)
        qc, dqc = call_plant.advance(t, tau, dt, substeps, dist)
        none_plant.advance(t, tau - rows[0], dt, substeps)
        m.opt.timestep = h
        for j in range(substeps):
            bare.qfrc_applied[:] = tau - rows[j]
            mujoco.mj_step(m, bare)
        assert np.array_equal(qr, bare.qpos) and np.array_equal(dqr, bare.qvel)
        assert np.array_equal(qc, qr) and np.array_equal(dqc, dqr)
        assert np.array_equal(rows_plant.start_accel, call_plant.start_accel)
    # Without a disturbance the plant matches the engine stepping alone (nstep).
    check = mujoco.MjData(m)
    check.qpos[:], check.qvel[:] = q0, [0.5, -0.2]
    ref = _two_link(integrator=integrator, frictionloss=0.3)
    ref.reset(q0, np.array([0.5, -0.2]))
    for k in range(5):
        ref.advance(k * dt, tau, dt, substeps)
        check.qfrc_applied[:] = tau
        mujoco.mj_step(m, check, nstep=substeps)
    assert np.array_equal(ref.q, check.qpos) and np.array_equal(ref.dq, check.qvel)


def test_start_accel_is_the_engine_acceleration_at_the_start():
    plant = _two_link(frictionloss=0.2)
    q0, dq0 = np.array([0.3, 0.1]), np.array([0.4, -0.6])
    plant.reset(q0, dq0)
    tau, tau_d = np.array([5.0, 1.0]), np.array([0.3, -0.2])
    expected = plant.engine_accel(0.0, q0, dq0, tau, tau_d)
    plant.advance(0.0, tau, 1e-3, 4, np.tile(tau_d, (4, 1)))
    # The same evaluation up to the friction solver's warm start (a scratch MjData there).
    np.testing.assert_allclose(plant.start_accel, expected, rtol=1e-9, atol=1e-9)


def test_advance_rejects_disturbance_rows_of_the_wrong_shape(two_link):
    two_link.reset(np.zeros(2))
    with pytest.raises(ShapeError, match=r"MujocoPlant.disturbance: expected a callable or "
                                         r"shape \(4, 2\), got shape \(3, 2\)"):
        two_link.advance(0.0, np.zeros(2), 1e-3, 4, np.zeros((3, 2)))


@pytest.mark.parametrize("own, shown", [("Euler", "'Euler'"), ("RK4", "'RK4'"),
                                        ("implicitfast", "'implicitfast'"),
                                        ("implicit", "'model' (implicit)")])
def test_repr_shows_values_the_parameters_accept(own, shown):
    import ast
    import re

    xml = TWO_LINK_MJCF.replace("<option ", f'<option integrator="{own}" timestep="0.001" ')
    plant = MujocoPlant(xml, integrator="model", timestep="model")
    text = repr(plant)
    assert f"integrator={shown}, " in text and "EULER" not in text and "IMPLICIT" not in text
    assert "timestep='model' (0.001 s), integrator from the model" in text
    assert "contacts=False, joint_limits=False)" in text
    # Each value shown rebuilds a plant with the same engine settings.
    options = {key: ast.literal_eval(value) for key, value in
               re.findall(r"(integrator|timestep|contacts|joint_limits)=('[^']*'|\w+)", text)}
    again = MujocoPlant(xml, **options)
    assert again.model.opt.integrator == plant.model.opt.integrator
    assert again.model.opt.timestep == plant.model.opt.timestep
    assert "timestep=None (dt / substeps)" in repr(MujocoPlant(xml, integrator="model"))
