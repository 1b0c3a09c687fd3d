"""Task-space TDC family: equivalence with the joint-space laws, eq. (15) in task space,
singular configurations, the computed-torque baseline, validation and simulate()."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from test_controllers import GAINS, M_BAR, make, reference_bracket

import tdcontrol as tc
from tdcontrol import paper
from tdcontrol.cartesian import Circle, JointImage
from tdcontrol.controllers.task_space import (
    TaskSpaceANTSM,
    TaskSpaceCNTSM,
    TaskSpaceComputedTorque,
    TaskSpaceNTSM,
    TaskSpaceTDC,
)
from tdcontrol.errors import MeasurementError, ParameterError, ParameterTypeError, ShapeError
from tdcontrol.kinematics import Kinematics, TwoLinkKinematics
from test_kinematics import PlanarThreeLink

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow

DT = 1e-3
CLASSES = {"tdc": TaskSpaceTDC, "ntsm": TaskSpaceNTSM, "cntsm": TaskSpaceCNTSM,
           "antsm": TaskSpaceANTSM}
NAMES = {"tdc": ("kp", "kd"), "ntsm": ("k", "a", "rho2", "phi"),
         "cntsm": ("k", "a", "rho1", "rho2", "beta", "phi"),
         "antsm": ("k", "a", "rho1", "rho2", "beta", "phi")}


class Identity(Kinematics):
    """x = q for three joints: the task-space law must then be the joint-space law."""

    n = 3

    def position(self, q):
        return np.asarray(q, dtype=float).copy()

    def jacobian(self, q):
        return np.eye(3)

    def jacobian_dot_qdot(self, q, dq):
        return np.zeros(3)


def task(name, kinematics, gains=None, **kw):
    m = len(kinematics.task_axes)
    g = gains if gains is not None else {key: GAINS[key][:m] for key in NAMES[name]}
    return CLASSES[name](kinematics, dt=DT, **{**g, **kw})


@pytest.mark.parametrize("name,switching", [("tdc", None), ("ntsm", None), ("cntsm", None),
                                            ("antsm", "sat"), ("antsm", "sign")])
def test_with_identity_kinematics_the_task_law_is_the_joint_law(name, switching):
    """J = I, no damping, no posture task: torque, s and K_hat equal the compiled joint-space
    controller's sample for sample (same TDE, same law)."""
    kw = {"switching": switching} if switching else {}
    joint = make(name, **kw)
    ts = task(name, Identity(), M_bar=M_BAR, damping=0.0, posture_kp=0.0, posture_kd=0.0,
              **{key: GAINS[key] for key in NAMES[name]}, **kw)
    rng = np.random.default_rng(5)
    q = rng.normal(size=3) * 0.1
    joint.reset(q)
    ts.reset(q)
    for k in range(200):
        ref = rng.normal(size=(3, 3)) * 0.05
        tau_j = joint.step(k * DT, q, None, ref).copy()
        tau_t = ts.step(k * DT, q, None, ref).copy()
        np.testing.assert_allclose(tau_t, tau_j, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(ts.h_hat, joint.h_hat, rtol=1e-10, atol=1e-9)
        if name != "tdc":
            np.testing.assert_allclose(ts.s, joint.s, rtol=1e-12, atol=1e-12)
        if name == "antsm":
            np.testing.assert_allclose(ts.K_hat, joint.K_hat, rtol=0, atol=1e-12)
        q = q + rng.normal(size=3) * 1e-3


@pytest.mark.parametrize("name,switching", [("tdc", None), ("ntsm", None), ("cntsm", None),
                                            ("antsm", "sat"), ("antsm", "sign")])
def test_eq15_identity_in_task_space_with_an_exact_tde(name, switching):
    """A redundant planar arm (3 joints, task x-y) whose dynamics are M_bar ddq + h0 = tau,
    with a velocity sensor: the TDE is exact after the first sample, so ddq = ddq*, and with
    lambda = 0 the end effector's acceleration J ddq + dJ dq is the designed ddx* even with the
    posture task on: dde_x + (bracket - ddx_d) = 0 (eq. 15 with delta = 0, in task space)."""
    kin = PlanarThreeLink()
    kw = {"switching": switching} if switching else {}
    ctrl = task(name, kin, M_bar=M_BAR, damping=0.0, posture_kp=30.0, posture_kd=8.0, **kw)
    h0 = np.array([3.0, -1.0, 0.5])
    q, dq = np.array([0.4, 0.7, 0.5]), np.zeros(3)
    ctrl.reset(q)
    g = {key: GAINS[key][:2] for key in NAMES[name]}
    x0 = kin.position(q)
    checked = 0
    for k in range(80):
        t = k * DT
        ref = np.zeros((3, 3))
        ref[0, :2] = x0[:2] + 0.01 * np.array([np.sin(3 * t), np.cos(2 * t) - 1])
        ref[1, :2] = 0.01 * np.array([3 * np.cos(3 * t), -2 * np.sin(2 * t)])
        ref[2, :2] = 0.01 * np.array([-9 * np.sin(3 * t), -4 * np.cos(2 * t)])
        K_hat = ctrl.K_hat.copy() if name == "antsm" else 0.0
        tau = ctrl.step(t, q, dq, ref).copy()
        ddq = np.linalg.solve(M_BAR, tau - h0)
        if k >= 1:
            np.testing.assert_allclose(ctrl.h_hat, h0, rtol=0, atol=1e-9)
            J = kin.jacobian(q)[:2]
            ddx = J @ ddq + kin.jacobian_dot_qdot(q, dq)[:2]
            e, de = ref[0, :2] - kin.position(q)[:2], ref[1, :2] - J @ dq
            if name == "antsm":
                K_hat = ctrl.K_hat
            bracket = reference_bracket(name, e, de, ref[2, :2], K_hat, g, switching or "sat")
            np.testing.assert_allclose((ref[2, :2] - ddx) + (bracket - ref[2, :2]), 0.0,
                                       atol=1e-6)
            checked += 1
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
    assert checked == 79


def test_adaptive_gain_of_task_space_antsm_stays_in_its_bounds_and_rises_with_the_error():
    kin = TwoLinkKinematics()
    ctrl = TaskSpaceANTSM(kin, K_min=2.0, K_max=3.0, eta=200.0, Delta=1e-3)
    q = np.array([0.3, 1.2])
    ctrl.reset(q)
    x = kin.position(q)
    far = np.stack([x + [0.05, 0.0, 0.0], np.zeros(3), np.zeros(3)])
    seen = []
    for k in range(100):
        ctrl.step(k * DT, q, np.zeros(2), far)
        seen.append(ctrl.K_hat.copy())
    seen = np.array(seen)
    assert seen.min() >= 2.0 and seen.max() <= 3.0
    assert seen[-1, 0] == 3.0  # |s_x| > Delta throughout: K_hat climbs to K_max
    assert seen[-1, 1] == 2.0  # s_y = 0 < Delta: it stays at K_min
    assert np.all(np.diff(seen[:, 0]) >= 0.0)


@pytest.mark.parametrize("name", ["tdc", "ntsm", "cntsm", "antsm"])
def test_singular_two_link_pose_gives_bounded_torque(name):
    """Stretched out (q2 = 0) with a target beyond reach: the damped inverse keeps the joint
    acceleration command below ||ddx* - dJ dq|| / (2 lambda)."""
    kin = TwoLinkKinematics()
    lam = 0.02
    ctrl = CLASSES[name](kin, damping=lam, posture_kp=0.0, posture_kd=0.0, M_bar=0.05)
    q = np.zeros(2)
    ctrl.reset(q)
    target = np.array([[2.0, 0.3, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, 0.0]])
    for k in range(20):
        tau = ctrl.step(k * DT, q, np.zeros(2), target)
        assert np.all(np.isfinite(tau))
    # With a velocity sensor at rest the TDE term is tau(k-1): bound the increment.
    e = target[0, :2] - kin.position(q)[:2]
    de = target[1, :2]
    bound = 0.05 * np.linalg.norm(np.abs(e) * 100 + np.abs(de) * 100 + 100) / (2 * lam)
    tau_prev = ctrl.state[6 + 1].copy()  # the torque history row (L = 1)
    assert np.all(np.abs(tau - tau_prev) <= bound)
    # The exact pseudo-inverse would command an unbounded acceleration: J+ blows up near it.
    J = kin.jacobian(np.array([0.0, 1e-8]))
    assert np.linalg.norm(np.linalg.pinv(J[:2]), 2) > 1e7


def test_path_through_the_stretched_out_singularity_stays_bounded_with_damping():
    """The image of case 1 starts stretched out (q = 0) and crosses q2 = 0 again at t = 5 s:
    with the default damping the torques stay near the joint-space controller's; with (almost)
    none the resolved acceleration blows up at the start."""
    arm = paper.arm()
    kin = arm.kinematics()
    image = JointImage(paper.trajectory(1), kin)
    damped = tc.simulate(arm, TaskSpaceANTSM(kin), image, duration=6.0, q0=np.zeros(2))
    joint = paper.run(1, "antsm", duration=6.0)
    assert damped.ok, damped.message
    assert np.abs(damped.tau).max() < 1.5 * np.abs(joint.tau).max()
    assert np.linalg.norm(damped.x_d - damped.x, axis=1)[1000:].max() < 0.02  # [m]
    bare = tc.simulate(arm, TaskSpaceANTSM(kin, damping=1e-12), image, duration=6.0,
                       q0=np.zeros(2))
    assert not bare.ok or np.abs(bare.tau).max() > 100 * np.abs(damped.tau).max()


def test_task_space_computed_torque_with_an_exact_model_tracks_closely():
    arm = paper.arm()
    kin = arm.kinematics()
    image = JointImage(paper.trajectory(1), kin)
    ctrl = TaskSpaceComputedTorque(arm, kin, kp=400.0, kd=40.0, dt=DT)
    res = tc.simulate(arm, ctrl, image, duration=4.0, q0=np.zeros(2), velocity="measured")
    assert res.ok
    err = np.linalg.norm(res.x_d - res.x, axis=1)
    # Exact model, no disturbance: after the start at the stretched-out singularity only
    # sampling and the damping of the inverse remain.
    assert err[2000:].max() < 5e-5
    assert np.all(np.isnan(res.h_hat))


def test_task_space_results_carry_the_end_effector_and_round_trip(tmp_path):
    arm = paper.arm()
    kin = arm.kinematics()
    image = JointImage(paper.trajectory(1), kin)
    res = tc.simulate(arm, TaskSpaceANTSM(kin), image, duration=1.0, q0=np.zeros(2))
    assert res.x.shape == (1001, 3) and res.x_d.shape == (1001, 3)
    np.testing.assert_allclose(res.x, kin.positions(res.q))
    np.testing.assert_allclose(res.x_d, image.sample(res.t)[0])
    assert np.all(np.isnan(res.q_d)) and np.all(np.isnan(res.error))
    assert res.s.shape == (1001, 2) and res.K_hat.shape == (1001, 2)
    assert res.controller == "task-antsm"
    summary = res.metrics(windows={"late": (0.5, 1.0)})
    assert summary["position_rmse_mm"] == pytest.approx(tc.metrics.position_rmse(res))
    assert set(summary["position_windows_mm"]) == {"late"}
    back = tc.Result.load(res.save(tmp_path / "run.npz"))
    np.testing.assert_array_equal(back.x, res.x)
    np.testing.assert_array_equal(back.x_d, res.x_d)
    # A file without the end-effector series (a joint-space run, or an older file) loads.
    joint = dataclasses.replace(res, x=None, x_d=None)
    old = tc.Result.load(joint.save(tmp_path / "old.npz"))
    assert old.x is None and old.x_d is None


def test_two_link_stepped_plant_matches_the_fused_loop():
    """The two-link arm's stepping interface integrates as the fused loop does."""
    arm = paper.arm()
    ctrl = tc.ANTSM(2)
    fused = tc.simulate(arm, ctrl, paper.trajectory(1), duration=0.5,
                        disturbance=tc.signals.SineDisturbance(1.0, 0.5))
    kin = arm.kinematics()
    arm.reset(np.zeros(2), np.zeros(2))
    q, dq = np.zeros(2), np.zeros(2)
    dist = tc.signals.SineDisturbance(1.0, 0.5)
    for k in range(500):
        q, dq = arm.advance(k * DT, fused.tau[k], DT, 10, lambda t: dist.evaluate(t, 2))
    np.testing.assert_allclose(q, fused.q[500], atol=1e-12)
    np.testing.assert_allclose(dq, fused.dq[500], atol=1e-10)
    assert kin.position(q).shape == (3,)


def test_bad_measurement_policies():
    kin = TwoLinkKinematics()
    ctrl = TaskSpaceANTSM(kin)
    q = np.array([0.3, 1.2])
    ctrl.reset(q)
    ref = np.stack([kin.position(q), np.zeros(3), np.zeros(3)])
    ctrl.step(0.0, q, None, ref)
    K_before = ctrl.K_hat.copy()
    state_before = ctrl.state.copy()
    with pytest.raises(MeasurementError, match="non-finite measurement"):
        ctrl.step(DT, np.array([np.nan, 1.2]), None, ref)
    np.testing.assert_array_equal(ctrl.state, state_before)
    np.testing.assert_array_equal(ctrl.K_hat, K_before)
    held = TaskSpaceTDC(kin, on_bad_measurement="hold")
    held.reset(q)
    tau = held.step(0.0, q, None, ref).copy()
    np.testing.assert_array_equal(held.step(DT, np.array([np.inf, 0.0]), None, ref), tau)
    assert held.bad_measurements == 1


@pytest.mark.parametrize("name", sorted(CLASSES))
@pytest.mark.parametrize("where", ["q", "dq"])
def test_a_huge_finite_measurement_is_a_measurement_error_as_in_joint_space(name, where):
    """1e300 is finite: the task law overflows on it. Refused with the class and the message of
    the joint-space controllers (not a ParameterError about an internal array), the state
    unchanged and no RuntimeWarning; held with on_bad_measurement='hold'."""
    kin = TwoLinkKinematics()
    q = np.array([0.3, 1.2])
    ref = np.stack([kin.position(q), np.zeros(3), np.zeros(3)])
    huge = np.array([1e300, 1.2]) if where == "q" else q
    dq = None if where == "q" else np.array([1e300, 0.0])
    ctrl = CLASSES[name](kin)
    ctrl.reset(q)
    ctrl.step(0.0, q, None, ref)
    state, K_hat, x = ctrl.state.copy(), ctrl.K_hat.copy(), ctrl.x.copy()
    joint = tc.ANTSM(2)
    joint.reset(q)
    joint.step(0.0, q, None, np.zeros((3, 2)))
    with pytest.raises(MeasurementError) as expected:
        joint.step(DT, huge, dq, np.zeros((3, 2)))
    with pytest.raises(MeasurementError) as got, warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl.step(DT, huge, dq, ref)
    assert str(got.value) == str(expected.value).replace("ANTSM", type(ctrl).__name__)
    np.testing.assert_array_equal(ctrl.state, state)
    np.testing.assert_array_equal(ctrl.K_hat, K_hat)
    np.testing.assert_array_equal(ctrl.x, x)
    held = CLASSES[name](kin, on_bad_measurement="hold")
    held.reset(q)
    tau = held.step(0.0, q, None, ref).copy()
    np.testing.assert_array_equal(held.step(DT, huge, dq, ref), tau)
    assert held.bad_measurements == 1
    assert np.all(np.isfinite(held.step(2 * DT, q, None, ref)))


class Turning(TwoLinkKinematics):
    """The planar arm with an orientation (a turn about z by q1 + q2)."""

    has_orientation = True

    def rotation(self, q):
        c, s = np.cos(q[0] + q[1]), np.sin(q[0] + q[1])
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def angular_jacobian(self, q):
        return np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_an_improper_orientation_target_is_refused(name):
    kin = Turning()
    assert CLASSES[name](kin, orientation=np.eye(3)).m == 5
    with pytest.raises(ParameterError, match=rf"{CLASSES[name].__name__}.orientation must be a "
                                             r"proper rotation matrix \(R R\^T = I, det R = "
                                             r"\+1\), got array of shape \(3, 3\)"):
        CLASSES[name](kin, orientation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ParameterError, match="proper rotation matrix"):
        CLASSES[name](kin, orientation=2.0 * np.eye(3))


def test_validation_messages():
    kin = TwoLinkKinematics()
    with pytest.raises(ParameterError, match=r"TaskSpaceANTSM.a must be in \(1, 2\), got 2.5"):
        TaskSpaceANTSM(kin, a=2.5)
    with pytest.raises(ParameterTypeError,
                       match="TaskSpaceNTSM.kinematics must be a tdcontrol.kinematics."
                             "Kinematics, got TwoLinkArm"):
        TaskSpaceNTSM(paper.arm())
    with pytest.raises(ParameterError, match="TaskSpaceTDC.orientation needs a kinematics with "
                                             "orientation, TwoLinkKinematics has none"):
        TaskSpaceTDC(kin, orientation=np.eye(3))
    with pytest.raises(ParameterError, match="TaskSpaceCNTSM.damping must be >= 0, got -1"):
        TaskSpaceCNTSM(kin, damping=-1.0)
    with pytest.raises(ParameterError, match="TaskSpaceANTSM.K_min must be <= K_max"):
        TaskSpaceANTSM(kin, K_min=5.0, K_max=3.0)
    with pytest.raises(ShapeError, match="TaskSpaceComputedTorque: model has n = 2 joints, "
                                         "kinematics has 3"):
        TaskSpaceComputedTorque(paper.arm(), PlanarThreeLink())
    ctrl = TaskSpaceTDC(kin)
    with pytest.raises(ParameterError, match=r"TaskSpaceTDC.ref must hold 3 arrays \(x_d, dx_d, "
                                             r"ddx_d\), got 2"):
        ctrl.step(0.0, np.zeros(2), None, [np.zeros(3), np.zeros(3)])
    with pytest.raises(ShapeError, match="TaskSpaceTDC.x_d"):
        ctrl.step(0.0, np.zeros(2), None, [np.zeros(2), np.zeros(3), np.zeros(3)])


def test_simulate_checks_the_reference_of_a_task_space_controller():
    arm = paper.arm()
    ctrl = TaskSpaceTDC(arm.kinematics())
    with pytest.raises(ShapeError, match=r"simulate: a task-space controller tracks an "
                                         r"end-effector trajectory of n = 3 \(x, y, z\) \[m\], "
                                         r"got a trajectory with n = 2"):
        tc.simulate(arm, ctrl, paper.trajectory(1), duration=1.0, q0=np.zeros(2))
    circle = Circle([1.0, 0.5, 0.0], 0.05, 0.5, 2.0)
    with pytest.raises(ParameterError, match="simulate.q0 is required with a task-space "
                                             "controller"):
        tc.simulate(arm, ctrl, circle, duration=1.0)


def test_controllers_never_import_plants():
    import ast
    from pathlib import Path

    src = Path(tc.__file__).parent / "controllers" / "task_space.py"
    for node in ast.walk(ast.parse(src.read_text())):
        if isinstance(node, ast.ImportFrom):
            assert "plants" not in (node.module or "")


@pytest.mark.robots
def test_panda_singular_pose_gives_bounded_torque():
    """The Panda near full extension of its flange (sigma_min of J below 1 cm): the damped
    inverse keeps the torque bounded where the exact pseudo-inverse would not."""
    robots = pytest.importorskip("tdcontrol.robots")
    pytest.importorskip("mujoco")
    from tdcontrol.kinematics import damped_pinv

    plant = robots.load("panda")
    kin = plant.kinematics()
    q = np.array([0.0, 0.9, 0.0, -0.47, 0.0, 2.7, 0.0])  # found by a grid search
    J = kin.jacobian(q)
    assert np.linalg.svd(J, compute_uv=False).min() < 0.01
    ctrl = TaskSpaceANTSM(kin, damping=0.02, M_bar=0.05)
    ctrl.reset(q)
    x = kin.position(q)
    ref = np.stack([x + [0.0, 0.05, 0.05], np.zeros(3), np.zeros(3)])
    for k in range(10):
        tau = ctrl.step(k * DT, q, np.zeros(7), ref)
        assert np.all(np.isfinite(tau)) and np.abs(tau).max() < 50.0
    push = np.linalg.svd(J)[0][:, -1]  # the direction the arm can hardly move in
    assert (np.linalg.norm(np.linalg.pinv(J) @ push)
            > 10 * np.linalg.norm(damped_pinv(J, 0.02) @ push))


def _panda_circle(duration: float):
    """The Panda (MuJoCo), its flange's kinematics, the home pose of ``panda-payload``, the
    circle of ``panda-circle`` over ``duration`` [s] and the task-space ANTSM gains the tests
    run it with (the scenario's ``M_bar``, its torque limits); skips without MuJoCo."""
    pytest.importorskip("mujoco")
    from tdcontrol.cases import scenarios, task_space

    robots = pytest.importorskip("tdcontrol.robots")
    plant = robots.load("panda")
    kin = plant.kinematics()
    home = np.array(scenarios.info("panda-payload").points[0])
    circle = task_space.panda_circle_trajectory(kin, duration=duration)
    gains = {"M_bar": scenarios.scenario_M_bar("panda-payload")["M_bar"], "k": 0.435,
             "rho1": 8.0, "rho2": 8.0, "K_min": 8.0, "K_max": 40.0, "eta": 160.0,
             "tau_max": plant.torque_limit}
    return plant, kin, home, circle, gains


@pytest.mark.robots
def test_panda_holds_its_flange_orientation_when_asked():
    """With an orientation target the task has six coordinates; the flange keeps its
    orientation along the circle, and without the target it turns (the orientation is then
    left to the nullspace posture task)."""
    from tdcontrol.kinematics import rotation_error

    plant, kin, home, circle, gains = _panda_circle(duration=2.0)
    angles = {}
    for target in (kin.rotation(home), None):
        ctrl = TaskSpaceANTSM(kin, orientation=target, **gains)
        assert ctrl.m == (6 if target is not None else 3)
        res = tc.simulate(plant, ctrl, circle, duration=2.0, q0=home)
        assert res.ok, res.message
        assert res.s.shape == (2001, ctrl.m)
        R0 = kin.rotation(home)
        angles[target is None] = max(np.linalg.norm(rotation_error(R0, kin.rotation(q)))
                                     for q in res.q[1000::50])
        assert tc.metrics.position_rmse(res, (1.0, 2.0)) < 1.0  # [mm]
    # Measured: 0.003 deg held, 13 deg free (after the first second).
    assert np.degrees(angles[False]) < 0.05
    assert np.degrees(angles[True]) > 1.0


def test_simulate_batch_refuses_a_task_space_controller():
    arm = paper.arm()
    circle = Circle([1.0, 0.5, 0.0], 0.05, 0.5, 1.0)
    with pytest.raises(ParameterError, match="simulate_batch.controller: TaskSpaceANTSM has no "
                                             "compiled kernel"):
        tc.simulate_batch(arm, TaskSpaceANTSM(arm.kinematics()), circle, duration=1.0)


# ---------------------------------------------------------------------------------------------
# the compiled sample (controllers/_task_kernels.py) against the Python path

#: Agreement of the compiled sample with the Python path along a closed loop, relative to the
#: largest torque of the sample: measured 3e-15 to 1.3e-13 on the two-link arm (3 s, the
#: sign-switching ANTSM the largest), 2e-15 on the Panda.
LOCKSTEP_RTOL = 1e-12


def lockstep(cls, kinematics, **kw):
    """A ``cls`` controller whose every sample also runs, on a twin built with the same
    arguments, the Python path (fed the same measurement and reference), and keeps the largest
    differences: torque (relative to the sample's largest), s, K_hat, h_hat, x."""

    class Lockstep(cls):
        def reset(self, q0):
            super().reset(q0)
            self.twin.reset(q0)

        def step(self, t, q_meas, dq_meas=None, ref=None):
            tau = super().step(t, q_meas, dq_meas, ref)
            other = self.twin.step(t, q_meas, dq_meas, ref)
            scale = max(np.abs(other).max(), 1e-300)
            self.worst["tau"] = max(self.worst["tau"], np.abs(tau - other).max() / scale)
            for name in ("s", "K_hat", "h_hat", "x"):
                a, b = getattr(self, name), getattr(self.twin, name)
                assert np.array_equal(np.isnan(a), np.isnan(b)), name
                gap = np.abs(a - b)[~np.isnan(a)]
                self.worst[name] = max(self.worst[name], gap.max(initial=0.0))
            self.samples += 1
            return tau

    ctrl = Lockstep(kinematics, **kw)
    ctrl.twin = cls(kinematics, **kw)
    ctrl.twin._prefer_python = True
    ctrl.worst = dict.fromkeys(("tau", "s", "K_hat", "h_hat", "x"), 0.0)
    ctrl.samples = 0
    return ctrl


def test_the_compiled_sample_runs_where_it_applies():
    q = np.array([0.3, 1.2])
    for ctrl in (TaskSpaceTDC(TwoLinkKinematics()), TaskSpaceANTSM(TwoLinkKinematics())):
        assert not ctrl.compiled_step  # decided at reset
        ctrl.reset(q)
        assert ctrl.compiled_step
    python = [TaskSpaceANTSM(PlanarThreeLink()),  # a user's kinematics: no compiled form
              TaskSpaceANTSM(TwoLinkKinematics(), damping=0.0),  # the SVD pseudo-inverse
              TaskSpaceComputedTorque(paper.arm(), TwoLinkKinematics())]  # model-based
    for ctrl in python:
        ctrl.reset(np.zeros(ctrl.n) + 0.3)
        assert not ctrl.compiled_step
    ctrl = TaskSpaceANTSM(TwoLinkKinematics())
    ctrl._prefer_python = True
    ctrl.reset(q)
    assert not ctrl.compiled_step
    # The logged arrays are the same objects before and after the compiled sample is bound.
    ctrl = TaskSpaceANTSM(TwoLinkKinematics())
    s, K_hat, x = ctrl.s, ctrl.K_hat, ctrl.x
    ctrl.reset(q)
    ctrl.step(0.0, q, None, np.stack([np.ones(3), np.zeros(3), np.zeros(3)]))
    assert ctrl.compiled_step and ctrl.s is s and ctrl.K_hat is K_hat and ctrl.x is x
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(x))


@pytest.mark.parametrize("name,switching", [("tdc", None), ("ntsm", None), ("cntsm", None),
                                            ("antsm", "sat"), ("antsm", "sign")])
@pytest.mark.parametrize("velocity", ["difference", "measured"])
def test_compiled_sample_gives_the_python_torques_along_a_two_link_closed_loop(
        name, switching, velocity):
    """simulate on the paper's arm (Cartesian case 1 with its disturbance, through the
    stretched-out singularity at the start), the compiled sample and the Python path in
    lockstep on the same measurements."""
    arm = paper.arm()
    kin = arm.kinematics()
    kw = {"switching": switching} if switching else {}
    ctrl = lockstep(CLASSES[name], kin, M_bar=paper.PAPER_GAINS["M_bar"], **kw)
    res = tc.simulate(arm, ctrl, JointImage(paper.trajectory(1), kin), duration=1.5,
                      q0=np.zeros(2), velocity=velocity,
                      disturbance=tc.signals.SineDisturbance(1.0, 0.5))
    assert res.ok, res.message
    assert ctrl.compiled_step and not ctrl.twin.compiled_step
    assert ctrl.samples == 1501
    assert ctrl.worst["tau"] < LOCKSTEP_RTOL, ctrl.worst
    for key in ("s", "K_hat", "x"):
        assert ctrl.worst[key] < 1e-12, ctrl.worst
    assert ctrl.worst["h_hat"] < LOCKSTEP_RTOL * np.abs(res.tau).max()
    # K_hat moved: the adaptation ran in both
    if name == "antsm":
        assert np.ptp(res.K_hat[:, 0]) > 0.0


@pytest.mark.robots
@pytest.mark.parametrize("orient", [False, True])
def test_compiled_sample_gives_the_python_torques_along_a_panda_closed_loop(orient):
    """The Panda's flange on the circle of panda-circle (with and without an orientation
    target): MuJoCo's kinematics called from the compiled sample against the Python path."""
    plant, kin, home, circle, gains = _panda_circle(duration=0.5)
    ctrl = lockstep(TaskSpaceANTSM, kin, orientation=kin.rotation(home) if orient else None,
                    **gains)
    res = tc.simulate(plant, ctrl, circle, duration=0.5, q0=home)
    assert res.ok, res.message
    assert ctrl.compiled_step and ctrl.m == (6 if orient else 3)
    assert ctrl.worst["tau"] < LOCKSTEP_RTOL, ctrl.worst
    for key in ("s", "K_hat", "x"):
        assert ctrl.worst[key] < 1e-12, ctrl.worst


@pytest.mark.parametrize("prefer_python", [False, True])
@pytest.mark.parametrize("policy", ["raise", "hold"])
def test_both_paths_refuse_and_hold_alike(prefer_python, policy):
    """Non-finite and overflowing measurements and references: the same errors and the same
    state on both paths, and the next good sample the same torque."""
    kin = TwoLinkKinematics()
    q = np.array([0.3, 1.2])
    ref = np.stack([kin.position(q) + [0.01, 0.0, 0.0], np.zeros(3), np.zeros(3)])
    bad_ref = ref.copy()
    bad_ref[1, 1] = np.inf
    samples = [(q, None, ref), (np.array([np.nan, 1.2]), None, ref), (q, None, bad_ref),
               (np.array([1e300, 1.2]), None, ref), (q, np.array([0.0, 1e300]), ref),
               (q + 1e-3, None, ref), (q + 2e-3, np.array([0.1, -0.2]), ref)]
    runs = []
    for python in (prefer_python, True):
        ctrl = TaskSpaceANTSM(kin, on_bad_measurement=policy)
        ctrl._prefer_python = python
        ctrl.reset(q)
        assert ctrl.compiled_step is not python
        seen = []
        for k, (qk, dqk, rk) in enumerate(samples):
            try:
                out = ("tau", ctrl.step(k * DT, qk, dqk, rk).copy())
            except (MeasurementError, ParameterError) as exc:
                out = (type(exc).__name__, str(exc))
            seen.append((out, ctrl.state.copy(), ctrl.s.copy(), ctrl.K_hat.copy(),
                         ctrl.x.copy(), ctrl.bad_measurements))
        runs.append(seen)
    for a, b in zip(*runs, strict=True):
        assert a[0][0] == b[0][0]
        if a[0][0] == "tau":
            np.testing.assert_allclose(a[0][1], b[0][1], rtol=1e-12)
        else:
            assert a[0][1] == b[0][1]
        for x, y in zip(a[1:5], b[1:5], strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
        assert a[5] == b[5]
    assert runs[0][-1][5] == (4 if policy == "hold" else 0)


def test_compiled_sample_survives_pickling_mid_run():
    """Pickled and copied mid-run, a controller goes on with the same samples (its compiled
    kinematics' address is fetched again, its task state comes along)."""
    import copy
    import pickle

    kin = TwoLinkKinematics()
    q = np.array([0.3, 1.2])
    ref = np.stack([kin.position(q) + [0.02, -0.01, 0.0], np.zeros(3), np.zeros(3)])
    ctrl = TaskSpaceANTSM(kin)
    ctrl.reset(q)
    for k in range(20):
        ctrl.step(k * DT, q + 1e-4 * k, None, ref)
    copies = [pickle.loads(pickle.dumps(ctrl)), copy.deepcopy(ctrl)]
    for k in range(20, 40):
        tau = ctrl.step(k * DT, q + 1e-4 * k, None, ref).copy()
        for other in copies:
            assert other.compiled_step
            np.testing.assert_array_equal(other.step(k * DT, q + 1e-4 * k, None, ref), tau)
            np.testing.assert_array_equal(other.K_hat, ctrl.K_hat)
            np.testing.assert_array_equal(other.x, ctrl.x)
