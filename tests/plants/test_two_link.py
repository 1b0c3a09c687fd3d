"""The paper's arm: inertia, Coriolis structure, energy, and the compiled kernel."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tdcontrol import TwoLinkArm
from tdcontrol.errors import ParameterError
from tdcontrol.plants import kernels as PK
from tdcontrol.plants.base import Plant

angles = st.floats(-np.pi, np.pi)
rates = st.floats(-5.0, 5.0)


@given(q1=angles, q2=angles)
def test_mass_matrix_is_symmetric_positive_definite(q1, q2):
    M = TwoLinkArm().mass_matrix([q1, q2])
    assert np.array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0.0


def test_mass_matrix_matches_eq_34():
    arm = TwoLinkArm()
    M = arm.mass_matrix([0.3, 0.0])
    # cos(q2) = 1: M11 = 0.64 + 1.6 + 2 = 4.24, M12 = 0.64 + 0.8 = 1.44, M22 = 0.64
    np.testing.assert_allclose(M, [[4.24, 1.44], [1.44, 0.64]], rtol=1e-15)


def test_gravity_at_horizontal_rest():
    # Erratum 2: G holds the g cos terms; at q = 0: [(m1 + m2) l1 g + m2 l2 g, m2 l2 g].
    np.testing.assert_allclose(TwoLinkArm().gravity([0.0, 0.0]), [2 * 9.8 + 0.8 * 9.8, 0.8 * 9.8])


def test_coriolis_second_row_has_dq1_squared():
    # Erratum 3: C dq row 2 is + l1 l2 m2 sin(q2) dq1^2.
    arm = TwoLinkArm()
    q, dq = np.array([0.0, 0.5]), np.array([2.0, 0.0])
    cdq = arm.bias(q, dq) - arm.gravity(q)
    np.testing.assert_allclose(cdq, [0.0, 0.8 * np.sin(0.5) * 4.0], atol=1e-14)


@settings(max_examples=50)
@given(q1=angles, q2=angles, dq1=rates, dq2=rates)
def test_mdot_minus_2c_is_skew_symmetric(q1, q2, dq1, dq2):
    arm = TwoLinkArm()
    q, dq = np.array([q1, q2]), np.array([dq1, dq2])
    eps = 1e-6
    Mdot = (arm.mass_matrix(q + eps * dq) - arm.mass_matrix(q - eps * dq)) / (2 * eps)
    S = Mdot - 2.0 * arm.coriolis_matrix(q, dq)
    np.testing.assert_allclose(S + S.T, 0.0, atol=1e-7)
    np.testing.assert_allclose(arm.coriolis_matrix(q, dq) @ dq, arm.bias(q, dq) - arm.gravity(q),
                               atol=1e-12)


def _rk4_passive(arm, q, dq, h, steps):
    """Plain RK4 of the unforced arm through the compiled kernel."""
    kind, p = arm.kernel()
    M, b, out = np.empty((2, 2)), np.empty(2), np.empty(2)
    zero = np.zeros(2)

    def f(q, dq):
        PK.plant_accel(kind, p, 0.0, q, dq, zero, zero, M, b, out)
        return out.copy()

    for _ in range(steps):
        k1q, k1v = dq, f(q, dq)
        k2q, k2v = dq + h / 2 * k1v, f(q + h / 2 * k1q, dq + h / 2 * k1v)
        k3q, k3v = dq + h / 2 * k2v, f(q + h / 2 * k2q, dq + h / 2 * k2v)
        k4q, k4v = dq + h * k3v, f(q + h * k3q, dq + h * k3v)
        q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        dq = dq + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q, dq


def test_energy_is_conserved_without_friction_torque_or_disturbance():
    arm = TwoLinkArm(Fv=0.0, Fc=0.0)
    q0, dq0 = np.array([0.4, -0.3]), np.array([1.0, -2.0])
    e0 = arm.energy(q0, dq0)
    q, dq = _rk4_passive(arm, q0, dq0, 1e-4, 20000)  # 2 s of free swinging
    assert abs(q - q0).max() > 0.1  # it really moved
    assert abs(arm.energy(q, dq) - e0) < 1e-9 * max(1.0, abs(e0))


def test_friction_dissipates_energy():
    arm = TwoLinkArm(Fv=5.0, Fc=0.0)
    q0, dq0 = np.array([0.4, -0.3]), np.array([1.0, -2.0])
    q, dq = _rk4_passive(arm, q0, dq0, 1e-4, 5000)
    assert arm.energy(q, dq) < arm.energy(q0, dq0) - 0.1


def test_kernel_accel_matches_python_dynamics():
    arm = TwoLinkArm()
    kind, p = arm.kernel()
    rng = np.random.default_rng(1)
    M, b, out = np.empty((2, 2)), np.empty(2), np.empty(2)
    for _ in range(20):
        q, dq, tau, td = (rng.normal(size=2) for _ in range(4))
        PK.plant_accel(kind, p, 0.0, q, dq, tau, td, M, b, out)
        np.testing.assert_allclose(out, arm.accel(0.0, q, dq, tau, td), rtol=1e-12, atol=1e-12)


def test_payload_adds_tip_mass_from_its_time_on():
    arm = TwoLinkArm(payload=0.5, payload_time=2.0)
    q = [0.1, 0.2]
    np.testing.assert_allclose(arm.mass_matrix(q, t=1.0), TwoLinkArm().mass_matrix(q))
    np.testing.assert_allclose(arm.mass_matrix(q, t=2.0), TwoLinkArm(m2=1.5).mass_matrix(q))


@pytest.mark.parametrize("n", [3, 5, 7])
def test_cholesky_solve_matches_numpy(n):
    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n))
    M = A @ A.T + n * np.eye(n)
    rhs = rng.normal(size=n)
    out = np.empty(n)
    assert PK.solve_spd(M.copy(), rhs.copy(), out)
    np.testing.assert_allclose(out, np.linalg.solve(M, rhs), rtol=1e-12)
    assert not PK.solve_spd(-M.copy(), rhs.copy(), out)


@pytest.mark.parametrize("substeps", [1, 10])
def test_compiled_advance_is_plant_advance_bit_for_bit(substeps):
    """TwoLinkArm.advance (one compiled call per sample) takes the stages of the generic
    Plant.advance (Python through rk4_sample.py_func): the same bits, with a payload that
    switches on inside a sample and a disturbance evaluated at every stage."""
    def dist(t):
        return np.array([np.sin(np.pi * t), 0.3 * np.cos(t)])

    fast, slow = (TwoLinkArm(payload=1.0, payload_time=0.0105) for _ in range(2))
    fast.reset([0.1, 0.2])
    slow.reset([0.1, 0.2])
    for k in range(40):
        tau = np.array([10.0 * np.sin(k), 3.0])
        a = fast.advance(k * 1e-3, tau, 1e-3, substeps, dist)
        b = Plant.advance(slow, k * 1e-3, tau, 1e-3, substeps, dist)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], [0.1, 0.2])  # it moved


def test_advance_before_reset_is_refused():
    with pytest.raises(ParameterError, match="reset"):
        TwoLinkArm().advance(0.0, np.zeros(2), 1e-3)
