"""Kinematics (two-link, MuJoCo, user-written), the damped inverse, rotation errors, Cartesian
trajectories and the Cartesian metrics."""

from __future__ import annotations

import types

import numpy as np
import pytest

from tdcontrol import metrics, paper
from tdcontrol.cartesian import Circle, JointImage, Line, joint_reference
from tdcontrol.errors import ParameterError, ParameterTypeError, ShapeError
from tdcontrol.kinematics import (
    Kinematics,
    TwoLinkKinematics,
    damped_pinv,
    rotation_error,
    rotation_vector,
)

RNG = np.random.default_rng(11)


def fd_jacobian(position, q, h=1e-6):
    cols = [(position(q + h * e) - position(q - h * e)) / (2 * h) for e in np.eye(len(q))]
    return np.stack(cols, axis=1)


def fd_jdot_qdot(jacobian, q, dq, h=1e-6):
    return (jacobian(q + h * dq) - jacobian(q - h * dq)) @ dq / (2 * h)


def rodrigues(w):
    theta = np.linalg.norm(w)
    if theta == 0:
        return np.eye(3)
    k = w / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * Kx @ Kx


class PlanarThreeLink(Kinematics):
    """A user-written kinematics: three links in the x-y plane, only position and Jacobian
    (jacobian_dot_qdot from the base class's finite difference)."""

    n = 3
    task_axes = (0, 1)

    def __init__(self, lengths=(0.6, 0.5, 0.3)):
        self.l = np.asarray(lengths)

    def position(self, q):
        c = np.cumsum(q)
        return np.array([self.l @ np.cos(c), self.l @ np.sin(c), 0.0])

    def jacobian(self, q):
        c = np.cumsum(q)
        J = np.zeros((3, 3))
        for j in range(3):
            J[0, j] = -np.sum(self.l[j:] * np.sin(c[j:]))
            J[1, j] = np.sum(self.l[j:] * np.cos(c[j:]))
        return J


# ---------------------------------------------------------------------------------------------
# two-link


def test_two_link_position_matches_the_paper_geometry():
    kin = TwoLinkKinematics()
    np.testing.assert_allclose(kin.position([0.0, 0.0]), [1.8, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(kin.position([np.pi / 2, -np.pi / 2]), [0.8, 1.0, 0.0],
                               atol=1e-15)
    # The energy of TwoLinkArm puts the tip at height y1 + l2 sin(q1 + q2): same convention.
    q = np.array([0.4, -1.1])
    assert kin.position(q)[1] == pytest.approx(np.sin(0.4) + 0.8 * np.sin(-0.7), abs=1e-15)
    assert kin.task_axes == (0, 1)


@pytest.mark.parametrize("trial", range(5))
def test_two_link_jacobian_and_drift_against_finite_differences(trial):
    kin = TwoLinkKinematics(1.3, 0.7)
    q, dq = RNG.uniform(-3, 3, 2), RNG.uniform(-2, 2, 2)
    np.testing.assert_allclose(kin.jacobian(q), fd_jacobian(kin.position, q), atol=1e-8)
    np.testing.assert_allclose(kin.jacobian_dot_qdot(q, dq), fd_jdot_qdot(kin.jacobian, q, dq),
                               atol=1e-7)


def test_default_drift_is_the_finite_difference_of_the_jacobian():
    kin = TwoLinkKinematics()
    q, dq = np.array([0.3, 0.9]), np.array([-1.5, 2.0])
    default = Kinematics.jacobian_dot_qdot(kin, q, dq)
    np.testing.assert_allclose(default, kin.jacobian_dot_qdot(q, dq), atol=1e-7)


def test_user_written_kinematics_gets_a_drift_and_batched_positions():
    kin = PlanarThreeLink()
    q, dq = RNG.uniform(-1, 1, 3), RNG.uniform(-1, 1, 3)
    np.testing.assert_allclose(kin.jacobian(q), fd_jacobian(kin.position, q), atol=1e-8)
    c, w = np.cumsum(q), np.cumsum(dq)
    exact = -np.array([kin.l @ (np.cos(c) * w**2), kin.l @ (np.sin(c) * w**2), 0.0])
    np.testing.assert_allclose(kin.jacobian_dot_qdot(q, dq), exact, atol=1e-8)
    qs = RNG.uniform(-1, 1, (4, 3))
    np.testing.assert_allclose(kin.positions(qs), [kin.position(r) for r in qs])
    with pytest.raises(NotImplementedError, match="PlanarThreeLink has no orientation"):
        kin.rotation(q)


def test_two_link_inverse_round_trip_and_out_of_reach():
    kin = TwoLinkKinematics()
    for elbow in (1, -1):
        q = kin.inverse([0.9, 0.7], elbow=elbow)
        np.testing.assert_allclose(kin.position(q)[:2], [0.9, 0.7], atol=1e-12)
        assert np.sign(q[1]) == elbow
    with pytest.raises(ParameterError,
                       match=r"TwoLinkKinematics.inverse.x must be within reach, \|x\| in "
                             r"\[0.2, 1.8\] m, got \[2, 0\]"):
        kin.inverse([2.0, 0.0])
    with pytest.raises(ParameterError, match="TwoLinkKinematics.l1 must be > 0, got -1"):
        TwoLinkKinematics(l1=-1.0)


@pytest.mark.parametrize("x, exc, message", [
    ([np.nan, 0.0, 0.0], ParameterError,
     r"TwoLinkKinematics.inverse.x must contain only finite numbers, got \[nan, 0, 0\]"),
    ([np.inf, 0.0], ParameterError, "TwoLinkKinematics.inverse.x must contain only finite"),
    ([1e300, 0.0], ParameterError, "TwoLinkKinematics.inverse.x must be within reach"),
    ([0.5], ShapeError, r"TwoLinkKinematics.inverse.x must have shape \(2,\) or \(3,\)"),
    ("far", ParameterTypeError, "TwoLinkKinematics.inverse.x"),
])
def test_two_link_inverse_refuses_non_finite_and_malformed_targets(x, exc, message):
    with pytest.raises(exc, match=message):
        TwoLinkKinematics().inverse(x)
    with pytest.raises(ParameterError, match="TwoLinkKinematics.inverse.elbow must be 1 or -1"):
        TwoLinkKinematics().inverse([0.9, 0.7], elbow=True)


def test_two_link_arm_hands_out_its_kinematics():
    kin = paper.arm(l2=0.5).kinematics()
    assert isinstance(kin, TwoLinkKinematics)
    assert (kin.l1, kin.l2) == (1.0, 0.5)


# ---------------------------------------------------------------------------------------------
# damped least squares, rotations


def test_damped_pinv_is_the_pseudo_inverse_without_damping_and_bounded_with_it():
    J = RNG.normal(size=(3, 7))
    np.testing.assert_allclose(damped_pinv(J, 0.0), np.linalg.pinv(J), atol=1e-12)
    lam = 0.05
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    expected = Vt.T @ np.diag(sv / (sv**2 + lam**2)) @ U.T
    np.testing.assert_allclose(damped_pinv(J, lam), expected, atol=1e-12)
    singular = np.array([[1.0, 1.0], [0.0, 1e-9], [0.0, 0.0]])  # sigma_min ~ 7e-10
    norm = np.linalg.norm(damped_pinv(singular, lam), 2)
    assert norm <= 1.0 / (2 * lam) + 1e-12
    assert np.linalg.norm(np.linalg.pinv(singular, rcond=1e-15), 2) > 1e8


@pytest.mark.parametrize("w", [[0.3, -0.2, 0.1], [0.0, 0.0, 1e-10], [0.0, 3.14159, 0.0],
                               [np.pi / np.sqrt(3)] * 3])
def test_rotation_vector_inverts_rodrigues(w):
    w = np.asarray(w)
    got = rotation_vector(rodrigues(w))
    if np.linalg.norm(w) > np.pi - 1e-4:  # a half turn: +w and -w are the same rotation
        assert min(np.linalg.norm(got - w), np.linalg.norm(got + w)) < 1e-5
    else:
        np.testing.assert_allclose(got, w, atol=1e-9)


def test_rotation_error_takes_R_onto_R_d():
    R = rodrigues(np.array([0.2, 0.5, -0.4]))
    R_d = rodrigues(np.array([-0.1, 0.3, 0.2]))
    e = rotation_error(R_d, R)
    np.testing.assert_allclose(rodrigues(e) @ R, R_d, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Cartesian trajectories


def finite_difference_check(traj, t):
    x, dx, ddx = traj.sample(t)
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(x, h, axis=0)[1:-1], dx[1:-1], atol=1e-4)
    np.testing.assert_allclose(np.gradient(dx, h, axis=0)[1:-1], ddx[1:-1], atol=2e-3)


def test_circle_starts_at_rest_stays_on_the_circle_and_reaches_its_frequency():
    c = np.array([0.4, 0.1, 0.5])
    circle = Circle(c, 0.05, 0.5, 10.0, u=[0, 1, 0], w=[0, 0, 1], ramp=1.0)
    t = np.linspace(0.0, 10.0, 20001)
    x, dx, ddx = circle.sample(t)
    np.testing.assert_allclose(np.linalg.norm(x - c, axis=1), 0.05, atol=1e-12)
    np.testing.assert_allclose(x[:, 0], 0.4, atol=1e-15)  # in the y-z plane
    np.testing.assert_allclose(x[0], c + [0, 0.05, 0], atol=1e-15)
    np.testing.assert_allclose(dx[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(ddx[0], 0.0, atol=1e-15)
    speed = np.linalg.norm(dx[t > 1.0], axis=1)
    np.testing.assert_allclose(speed, 0.05 * 2 * np.pi * 0.5, rtol=1e-12)
    finite_difference_check(circle, t)
    assert circle.covers(10.0) and not circle.covers(10.5)


def test_circle_rejects_bad_arguments():
    with pytest.raises(ParameterError, match="Circle.radius must be > 0, got 0"):
        Circle([0, 0, 0], 0.0, 1.0, 1.0)
    with pytest.raises(ParameterError, match=r"Circle.w \(its part orthogonal to u\) must be "
                                             r"a non-zero vector"):
        Circle([0, 0, 0], 0.1, 1.0, 1.0, u=[1, 0, 0], w=[2, 0, 0])


def test_line_is_quintic_and_rests_at_both_ends():
    line = Line([0, 0, 0], [0.1, -0.2, 0.3], 1.0, 3.0)
    t = np.linspace(0, 4, 4001)
    x, dx, ddx = line.sample(t)
    np.testing.assert_allclose(x[0], 0.0)
    np.testing.assert_allclose(x[-1], [0.1, -0.2, 0.3])
    # Every point lies on the segment.
    direction = np.array([0.1, -0.2, 0.3]) / np.linalg.norm([0.1, -0.2, 0.3])
    np.testing.assert_allclose(np.cross(x, direction), 0.0, atol=1e-15)
    finite_difference_check(line, t)


@pytest.mark.slow
def test_joint_image_is_the_forward_kinematics_of_the_joint_trajectory():
    kin = TwoLinkKinematics()
    image = JointImage(paper.trajectory(1), kin)
    t = np.linspace(0.0, 15.0, 15001)
    x, dx, ddx = image.sample(t)
    q, dq, _ = paper.trajectory(1).sample(t)
    np.testing.assert_allclose(x, kin.positions(q), atol=1e-15)
    finite_difference_check(image, t)
    assert image.duration == 15.0
    with pytest.raises(ParameterTypeError, match="JointImage.kinematics must be a Kinematics"):
        JointImage(paper.trajectory(1), "arm")


def test_joint_reference_puts_the_end_effector_on_the_path():
    kin = PlanarThreeLink()
    q0 = np.array([0.3, 0.6, 0.4])
    x0 = kin.position(q0)
    circle = Circle(x0 - [0.05, 0, 0], 0.05, 0.5, 2.0, ramp=0.5)
    t = np.arange(2001) * 1e-3
    ref = joint_reference(kin, circle, q0, t)
    q_d, dq_d, ddq_d = ref.sample(t)
    x_d, dx_d, ddx_d = circle.sample(t)
    np.testing.assert_allclose(kin.positions(q_d)[:, :2], x_d[:, :2], atol=1e-10)
    dx = np.array([kin.jacobian(q) @ w for q, w in zip(q_d, dq_d, strict=True)])
    np.testing.assert_allclose(dx[2:-2, :2], dx_d[2:-2, :2], atol=1e-5)
    assert np.abs(q_d - q0).max() < 0.5  # the nullspace pull keeps it near the start


@pytest.mark.slow
def test_joint_reference_refuses_a_path_that_leaves_the_reach():
    """The arm reaches 1.8 m: a line out to 2.5 m used to come back wound to |q| ~ 1900 rad
    without an error."""
    kin = TwoLinkKinematics()
    q0 = kin.inverse([1.0, 0.5])
    t = np.arange(2001) * 1e-3
    with pytest.raises(ParameterError,
                       match=r"joint_reference.trajectory must stay within reach of the arm; at "
                             r"t = 0.986 s \(sample 986\), x_d = \[1.73032, 0.5\] m is out of "
                             r"reach: the closest the end effector came is 0.00229\d* m away "
                             r"\(tolerance 1e-05 m\)"):
        joint_reference(kin, Line([1.0, 0.5, 0.0], [2.5, 0.5, 0.0], 0.0, 2.0), q0, t)
    # Up to the edge of the reach (stretched out) is fine.
    ref = joint_reference(kin, Line([1.0, 0.5, 0.0], [1.8, 0.0, 0.0], 0.0, 2.0), q0, t)
    assert np.abs(ref.q).max() < 2.0
    with pytest.raises(ParameterError, match="joint_reference.tolerance must be > 0"):
        joint_reference(kin, Line([1.0, 0.5, 0.0], [1.1, 0.5, 0.0], 0.0, 2.0), q0, t,
                        tolerance=0.0)
    with pytest.raises(ParameterError, match="joint_reference.t must be strictly increasing "
                                             "with at least 3 samples"):
        joint_reference(kin, Line([1.0, 0.5, 0.0], [1.1, 0.5, 0.0], 0.0, 2.0), q0, t[::-1])


# ---------------------------------------------------------------------------------------------
# metrics


def test_position_rmse_is_the_euclidean_distance_in_mm():
    t = np.arange(4) * 1.0
    x_d = np.zeros((4, 3))
    x = np.array([[0.003, 0.004, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.001], [0.0, 0.0, 0.0]])
    res = types.SimpleNamespace(t=t, x=x, x_d=x_d)
    assert metrics.position_rmse(res) == pytest.approx(1000 * np.sqrt((0.005**2 + 0.001**2) / 4))
    assert metrics.position_rmse(res, (0.0, 0.5)) == pytest.approx(5.0)
    with pytest.raises(ParameterError, match="position_rmse.result must have end-effector"):
        metrics.position_rmse(types.SimpleNamespace(t=t, x=None, x_d=None))


def test_orientation_rmse_in_degrees():
    R = np.stack([np.eye(3)] * 2)
    R_d = np.stack([rodrigues(np.array([0, 0, np.radians(3.0)])),
                    rodrigues(np.array([np.radians(4.0), 0, 0]))])
    assert metrics.orientation_rmse(R_d, R) == pytest.approx(np.sqrt((9 + 16) / 2))


# ---------------------------------------------------------------------------------------------
# MuJoCo


@pytest.mark.robots
def test_mujoco_two_link_kinematics_equals_the_analytic_arm():
    pytest.importorskip("mujoco")
    from test_mujoco_plant import TWO_LINK_MJCF

    from tdcontrol.plants.mujoco import MujocoPlant

    kin = MujocoPlant(TWO_LINK_MJCF).kinematics(body="link2", offset=(0.8, 0.0, 0.0))
    ref = TwoLinkKinematics()
    for _ in range(3):
        q, dq = RNG.uniform(-2, 2, 2), RNG.uniform(-2, 2, 2)
        # The MJCF arm moves in the x-z plane: (x, y) of the paper is (x, z) there.
        np.testing.assert_allclose(kin.position(q)[[0, 2]], ref.position(q)[:2], atol=1e-12)
        np.testing.assert_allclose(kin.jacobian(q)[[0, 2]], ref.jacobian(q)[:2], atol=1e-12)
        np.testing.assert_allclose(kin.jacobian_dot_qdot(q, dq)[[0, 2]],
                                   ref.jacobian_dot_qdot(q, dq)[:2], atol=1e-10)


@pytest.mark.robots
def test_panda_flange_kinematics_against_finite_differences():
    robots = pytest.importorskip("tdcontrol.robots")
    pytest.importorskip("mujoco")
    plant = robots.load("panda")
    kin = plant.kinematics()
    assert kin.n == 7 and kin.has_orientation
    q = plant.home + RNG.uniform(-0.3, 0.3, 7)
    dq = RNG.uniform(-1, 1, 7)
    np.testing.assert_allclose(kin.jacobian(q), fd_jacobian(kin.position, q), atol=1e-7)
    np.testing.assert_allclose(kin.jacobian_dot_qdot(q, dq), fd_jdot_qdot(kin.jacobian, q, dq),
                               atol=1e-6)
    # Angular Jacobian: column j is the rotation rate of R(q) per unit dq_j.
    R = kin.rotation(q)
    h = 1e-6
    cols = [rotation_vector(kin.rotation(q + h * e) @ R.T) / h for e in np.eye(7)]
    np.testing.assert_allclose(kin.angular_jacobian(q), np.stack(cols, axis=1), atol=1e-5)
    np.testing.assert_allclose(kin.angular_jacobian_dot_qdot(q, dq),
                               fd_jdot_qdot(kin.angular_jacobian, q, dq), atol=1e-6)
    # Reading the kinematics leaves the simulated state alone.
    np.testing.assert_array_equal(plant.q, plant.home)


@pytest.mark.robots
def test_mujoco_kinematics_rejects_unknown_names():
    robots = pytest.importorskip("tdcontrol.robots")
    pytest.importorskip("mujoco")
    plant = robots.load("panda")
    with pytest.raises(ParameterError, match="MujocoKinematics.body must be one of"):
        plant.kinematics(body="panda_link99")


# ---------------------------------------------------------------------------------------------
# compiled kinematics (Kinematics.compiled_handles)


def evaluate_compiled(kin, q, dq, orientation=False):
    """The compiled form of ``kin`` called through its address (as the task kernel calls it):
    ``(x, R, J, J_r, dJ dq, dJ_r dq)``."""
    import ctypes

    from tdcontrol.kinematics import out_layout

    handles = kin.compiled_handles()
    assert handles is not None
    n = len(q)
    jp, jr, dp, dr, _, size = out_layout.py_func(n)
    out = np.full(size, np.nan)
    p = ctypes.c_void_p
    fn = ctypes.CFUNCTYPE(None, p, p, p, p, ctypes.c_int64, ctypes.c_int64, p)(handles.address)
    ints, floats = np.ascontiguousarray(handles.ints), np.ascontiguousarray(handles.floats)
    q, dq = np.array(q, dtype=float), np.array(dq, dtype=float)
    fn(ints.ctypes.data, floats.ctypes.data, q.ctypes.data, dq.ctypes.data, n,
       int(orientation), out.ctypes.data)
    return (out[:3], out[3:12].reshape(3, 3), out[jp:jp + 3 * n].reshape(3, n),
            out[jr:jr + 3 * n].reshape(3, n), out[dp:dp + 3], out[dr:dr + 3])


def test_compiled_two_link_kinematics_is_the_closed_form():
    kin = TwoLinkKinematics(0.9, 0.7)
    for _ in range(50):
        q, dq = RNG.uniform(-3, 3, 2), RNG.uniform(-3, 3, 2)
        x, _, J, _, drift, _ = evaluate_compiled(kin, q, dq)
        np.testing.assert_array_equal(x, kin.position(q))  # the same expressions
        np.testing.assert_array_equal(J, kin.jacobian(q))
        # (dq1 + dq2)^2: numpy's pow against a product, an ulp apart at most
        np.testing.assert_allclose(drift, kin.jacobian_dot_qdot(q, dq), rtol=1e-14,
                                   atol=1e-14)
    # A user's kinematics has no compiled form: the controllers call its methods.
    assert PlanarThreeLink().compiled_handles() is None


@pytest.mark.parametrize("w", [[0.3, -0.2, 0.5], [1e-9, 0.0, 2e-9], [0.0, 0.0, 0.0],
                               [np.pi - 1e-7, 0.0, 0.0], [0.0, -(np.pi - 1e-9), 0.0],
                               [2.0, 1.0, -0.5]])
def test_compiled_rotation_error_is_rotation_error(w):
    from tdcontrol.kinematics import rotation_error_flat

    R_d = rodrigues(np.array([0.1, 0.7, -0.3]))
    R = rodrigues(np.asarray(w, dtype=float)).T @ R_d  # R_d R^T = exp(w)
    out = np.zeros(5)
    rotation_error_flat(R_d.ravel(), 0, np.r_[0.0, R.ravel()], 1, out, 2)
    np.testing.assert_allclose(out[2:], rotation_error(R_d, R), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out[2:], w, atol=1e-6)


@pytest.mark.robots
@pytest.mark.parametrize("where", [{}, {"body": "panda_link6", "offset": (0.05, -0.02, 0.1)}])
def test_compiled_panda_kinematics_is_the_engine_s(where):
    """The compiled form on the Panda (MuJoCo's C functions called from compiled code) against
    the Python methods: position, rotation and both Jacobians bit for bit, the drifts to the
    order of their sums."""
    robots = pytest.importorskip("tdcontrol.robots")
    pytest.importorskip("mujoco")
    plant = robots.load("panda")
    kin = plant.kinematics(**where)
    for _ in range(5):
        q, dq = plant.home + RNG.uniform(-0.5, 0.5, 7), RNG.uniform(-2, 2, 7)
        x, R, J, Jr, drift, drift_r = evaluate_compiled(kin, q, dq, orientation=True)
        np.testing.assert_allclose(x, kin.position(q), rtol=0, atol=1e-15)
        np.testing.assert_array_equal(R, kin.rotation(q))
        np.testing.assert_allclose(J, kin.jacobian(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(Jr, kin.angular_jacobian(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(drift, kin.jacobian_dot_qdot(q, dq), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(drift_r, kin.angular_jacobian_dot_qdot(q, dq), rtol=1e-12,
                                   atol=1e-12)
    np.testing.assert_array_equal(plant.q, plant.home)  # the private data only


SITE_ARM = """
<mujoco><worldbody><body name="a"><joint type="hinge" axis="0 0 1"/>
<geom type="capsule" size="0.03" fromto="0 0 0 0.4 0 0"/>
<body name="b" pos="0.4 0 0"><joint type="hinge" axis="0 1 0"/>
<geom type="capsule" size="0.03" fromto="0 0 0 0.3 0 0"/>
<body name="c" pos="0.3 0 0"><joint type="hinge" axis="1 0 0"/>
<geom type="sphere" size="0.03"/><site name="tip" pos="0.1 0.05 -0.02" euler="0.3 0.2 0.1"/>
</body></body></body></worldbody></mujoco>
"""


@pytest.mark.robots
def test_compiled_site_kinematics_and_the_cache_it_shares_with_the_methods():
    """A site's compiled form equals the methods; and a compiled evaluation, which moves the
    kinematics' private data, leaves the methods right at the next call (their cache of the
    position stages follows the data)."""
    pytest.importorskip("mujoco")
    from tdcontrol.plants.mujoco import MujocoPlant

    kin = MujocoPlant(SITE_ARM).kinematics(site="tip")
    qa, qb, dq = np.array([0.3, -0.4, 0.8]), np.array([-1.0, 0.6, 0.2]), np.array([1, -2, 3.0])
    x, R, J, Jr, drift, drift_r = evaluate_compiled(kin, qb, dq, orientation=True)
    np.testing.assert_array_equal(x, kin.position(qb))
    np.testing.assert_array_equal(R, kin.rotation(qb))
    np.testing.assert_array_equal(J, kin.jacobian(qb))
    np.testing.assert_array_equal(Jr, kin.angular_jacobian(qb))
    np.testing.assert_allclose(drift, kin.jacobian_dot_qdot(qb, dq), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(drift_r, kin.angular_jacobian_dot_qdot(qb, dq), rtol=1e-12,
                               atol=1e-12)
    xa = kin.position(qa)
    evaluate_compiled(kin, qb, dq)
    J_at_a = kin.jacobian(qa)  # the data is at qb now: the methods must notice
    np.testing.assert_allclose(J_at_a, fd_jacobian(kin.position, qa), atol=1e-8)
    np.testing.assert_array_equal(kin.position(qa), xa)
