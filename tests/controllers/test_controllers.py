"""The control laws against their equations, the TDE, the adaptive law and the model-free rule."""

import ast
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tdcontrol as tc
from tdcontrol.controllers import kernels as K
from tdcontrol.errors import MeasurementError

DT = 1e-3


def sig(x, p):
    return np.abs(x) ** p * np.sign(x)


def reference_bracket(name, e, de, ddq_d, K_hat, g, switching="sat"):
    """Numpy transcription of the bracket multiplying M_bar in eqs. (6), (11), (37)-(39)."""
    if name == "tdc":
        return ddq_d + g["kp"] * e + g["kd"] * de
    k, a, phi = g["k"], g["a"], g["phi"]
    s = e + k * sig(de, a)
    N = sig(de, 2 - a) / (a * k)
    if name == "ntsm":
        return ddq_d + N + g["rho2"] * np.clip(s / phi, -1, 1)
    if name == "antsm" and switching == "sign":
        return ddq_d + N + g["rho1"] * s + g["rho2"] * sig(s, g["beta"]) + K_hat * np.sign(s)
    out = ddq_d + N + g["rho1"] * s + g["rho2"] * np.clip(sig(s, g["beta"]) / phi ** g["beta"],
                                                          -1, 1)
    if name == "antsm":
        out = out + K_hat * np.clip(s / phi, -1, 1)
    return out


GAINS = {"k": np.array([1.0, 0.7, 1.3]), "a": np.array([1.2, 1.5, 1.8]),
         "rho1": np.array([2.0, 3.0, 1.0]), "rho2": np.array([2.0, 1.0, 4.0]),
         "beta": np.array([0.5, 0.3, 0.8]), "phi": np.array([0.05, 0.1, 0.02]),
         "kp": np.array([100.0, 50.0, 10.0]), "kd": np.array([20.0, 10.0, 5.0])}
M_BAR = np.array([[0.3, 0.05, 0.0], [0.05, 0.2, 0.01], [0.0, 0.01, 0.1]])


def make(name, **kw):
    g = {key: GAINS[key] for key in {
        "tdc": ("kp", "kd"), "ntsm": ("k", "a", "rho2", "phi"),
        "cntsm": ("k", "a", "rho1", "rho2", "beta", "phi"),
        "antsm": ("k", "a", "rho1", "rho2", "beta", "phi")}[name]}
    cls = {"tdc": tc.TDC, "ntsm": tc.NTSM, "cntsm": tc.CNTSM, "antsm": tc.ANTSM}[name]
    return cls(3, M_bar=M_BAR, dt=DT, **{**g, **kw})


@pytest.mark.parametrize("name,switching", [("tdc", None), ("ntsm", None), ("cntsm", None),
                                            ("antsm", "sat"), ("antsm", "sign")])
def test_eq15_identity_with_an_exact_tde(name, switching):
    """Plant M_bar ddq + h0 = tau with h0 constant and a velocity sensor: the TDE of eq. (4) is
    exact after the first sample, and substituting the law gives eq. (15) with delta = 0:
    ddot e + (bracket - ddq_d) = 0."""
    kw = {"switching": switching} if switching else {}
    ctrl = make(name, **kw)
    rng = np.random.default_rng(7)
    h0 = np.array([3.0, -1.0, 0.5])
    q, dq = np.zeros(3), np.zeros(3)
    ctrl.reset(q)
    checked = 0
    for k in range(60):
        t = k * DT
        ref = np.array([0.3 * np.sin(t + np.arange(3)), 0.3 * np.cos(t + np.arange(3)),
                        -0.3 * np.sin(t + np.arange(3))]) + rng.normal(scale=1e-3, size=(3, 3))
        tau = ctrl.step(t, q, dq, ref).copy()
        ddq = np.linalg.solve(M_BAR, tau - h0)  # the plant's acceleration over this sample
        if k >= 1:
            np.testing.assert_allclose(ctrl.h_hat, h0, rtol=0, atol=1e-9)  # eq. (4) exact
            e, de = ref[0] - q, ref[1] - dq
            K_hat = ctrl.K_hat if name == "antsm" else 0.0
            bracket = reference_bracket(name, e, de, ref[2], K_hat, GAINS, switching or "sat")
            dde = ref[2] - ddq
            np.testing.assert_allclose(dde + (bracket - ref[2]), 0.0, atol=1e-8)
            checked += 1
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
    assert checked == 59


@pytest.mark.parametrize("name", ["tdc", "ntsm", "cntsm", "antsm"])
def test_torque_is_M_bar_bracket_plus_tde(name):
    ctrl = make(name)
    rng = np.random.default_rng(3)
    q_prev = rng.normal(size=3)
    ctrl.reset(q_prev)
    taus, dqs = [np.zeros(3)], [np.zeros(3)]
    for k in range(5):
        q = q_prev + rng.normal(scale=1e-3, size=3)
        ref = rng.normal(size=(3, 3))
        K_hat = ctrl.state[K.ROW_K_HAT].copy()
        tau = ctrl.step(k * DT, q, None, ref).copy()
        dq = (q - q_prev) / DT
        ddq_prev = (dq - dqs[-1]) / DT if k > 0 else np.zeros(3)
        h_hat = taus[-1] - M_BAR @ ddq_prev
        bracket = reference_bracket(name, ref[0] - q, ref[1] - dq, ref[2], K_hat, GAINS)
        np.testing.assert_allclose(tau, M_BAR @ bracket + h_hat, rtol=1e-12, atol=1e-9)
        taus.append(tau)
        dqs.append(dq)
        q_prev = q


def test_start_up_has_zero_tde():
    ctrl = tc.ANTSM(2)
    ctrl.reset([0.1, 0.2])
    ctrl.step(0.0, np.array([0.1, 0.2]), None, np.zeros((3, 2)))
    np.testing.assert_array_equal(ctrl.h_hat, 0.0)
    np.testing.assert_array_equal(ctrl.K_hat, [2.0, 2.0])


def test_delay_of_several_samples_uses_tau_of_k_minus_L():
    ctrl = tc.TDC(1, M_bar=1e-9, L=3e-3, dt=1e-3)
    ctrl.reset([0.0])
    taus = []
    for k in range(8):
        ref = np.array([[0.1 * k], [0.0], [0.0]])
        taus.append(ctrl.step(k * DT, np.array([0.0]), None, ref).copy())
        if k >= 3:
            assert ctrl.h_hat[0] == pytest.approx(taus[k - 3][0], abs=1e-6)
        else:
            assert ctrl.h_hat[0] == pytest.approx(0.0, abs=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=200),
       st.floats(0.5, 3.0), st.floats(3.0, 20.0), st.floats(1.0, 500.0))
def test_K_hat_stays_in_bounds_for_any_input(qs, K_min, K_max, eta):
    ctrl = tc.ANTSM(1, K_min=K_min, K_max=K_max, eta=eta)
    ctrl.reset([0.0])
    ref = np.zeros((3, 1))
    for k, q in enumerate(qs):
        ctrl.step(k * DT, np.array([q]), None, ref)
        assert K_min <= ctrl.K_hat[0] <= K_max
        assert K_min <= ctrl.state[K.ROW_K_HAT, 0] <= K_max


def test_K_hat_rises_while_s_is_large_and_falls_while_small():
    ctrl = tc.ANTSM(1, eta=20.0, Delta=0.002)
    ctrl.reset([0.0])
    far = np.array([[1.0], [0.0], [0.0]])
    for k in range(100):
        ctrl.step(k * DT, np.array([0.0]), None, far)
    assert ctrl.state[K.ROW_K_HAT, 0] == pytest.approx(2.0 + 100 * DT * 20.0)
    near = np.zeros((3, 1))
    for k in range(100, 150):
        ctrl.step(k * DT, np.array([0.0]), None, near)
    assert ctrl.state[K.ROW_K_HAT, 0] == pytest.approx(2.0 + 50 * DT * 20.0)


def test_frozen_gain_when_not_adaptive():
    ctrl = tc.ANTSM(1, K0=7.0, adaptive=False)
    ctrl.reset([0.0])
    for k in range(20):
        ctrl.step(k * DT, np.array([0.0]), None, np.array([[1.0], [0.0], [0.0]]))
    assert ctrl.K_hat[0] == 7.0


def test_controllers_are_deterministic():
    rng = np.random.default_rng(0)
    qs = rng.normal(size=(50, 2))
    refs = rng.normal(size=(50, 3, 2))
    runs = []
    for _ in range(2):
        ctrl = tc.ANTSM(2)
        ctrl.reset(qs[0])
        runs.append(np.array([ctrl.step(k * DT, qs[k], None, refs[k]).copy()
                              for k in range(50)]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_nan_measurement_raises_and_leaves_state_untouched():
    ctrl = tc.ANTSM(2)
    ctrl.reset([0.0, 0.0])
    ref = np.full((3, 2), 0.1)
    ctrl.step(0.0, np.array([0.0, 0.0]), None, ref)
    before = ctrl.state.copy()
    with pytest.raises(MeasurementError, match="non-finite measurement at t = 0.001 s"):
        ctrl.step(1e-3, np.array([np.nan, 0.0]), None, ref)
    np.testing.assert_array_equal(ctrl.state, before)


def test_hold_policy_repeats_torque_and_ignores_the_bad_sample():
    rng = np.random.default_rng(5)
    qs = rng.normal(scale=0.01, size=(10, 2))
    refs = rng.normal(size=(10, 3, 2))
    clean = tc.ANTSM(2)
    held = tc.ANTSM(2, on_bad_measurement="hold")
    clean.reset(qs[0])
    held.reset(qs[0])
    for k in range(10):
        tau_clean = clean.step(k * DT, qs[k], None, refs[k]).copy()
        if k == 4:
            last = held.tau.copy()
            np.testing.assert_array_equal(held.step(k * DT, np.array([np.inf, 0.0]), None,
                                                    refs[k]), last)
        tau_held = held.step(k * DT, qs[k], None, refs[k]).copy()
        np.testing.assert_array_equal(tau_held, tau_clean)
    assert held.bad_measurements == 1


def test_torque_limit_is_applied_and_fed_to_the_tde():
    limited = tc.TDC(1, tau_max=1.0)
    limited.reset([0.0])
    far = np.array([[1.0], [0.0], [0.0]])
    tau0 = limited.step(0.0, np.array([0.0]), None, far).copy()
    assert tau0[0] == 1.0  # commanded 0.05 * 100 = 5 N m, clipped
    limited.step(DT, np.array([0.0]), None, far)
    assert limited.h_hat[0] == 1.0  # tau(k-1) in the TDE is the applied, clipped torque


def test_low_pass_filter_smooths_the_acceleration_estimate():
    rng = np.random.default_rng(2)
    noise = rng.normal(scale=1e-4, size=400)
    spread = {}
    for cutoff in (None, 20.0):
        ctrl = tc.TDC(1, accel_cutoff=cutoff)
        ctrl.reset([0.0])
        h = []
        for k in range(400):
            ctrl.step(k * DT, np.array([noise[k]]), None, np.zeros((3, 1)))
            h.append(ctrl.h_hat[0] + 0.0)
        spread[cutoff] = np.std(h[50:])
    assert spread[20.0] < 0.2 * spread[None]


def test_step_accepts_a_tuple_reference_and_checks_shapes():
    ctrl = tc.ANTSM(2)
    ctrl.reset([0.0, 0.0])
    tau = ctrl.step(0.0, [0.0, 0.0], None, ([0.1, 0.1], [0.0, 0.0], [0.0, 0.0]))
    assert tau.shape == (2,)
    with pytest.raises(tc.ShapeError, match=r"ANTSM.q_meas: expected shape \(2,\)"):
        ctrl.step(0.0, [0.0, 0.0, 0.0], None, np.zeros((3, 2)))


def test_computed_torque_with_an_exact_model_cancels_the_dynamics():
    arm = tc.TwoLinkArm()
    ct = tc.ComputedTorque(arm)
    q, dq = np.array([0.3, -0.2]), np.array([0.0, 0.0])
    ct.reset(q)
    ref = np.array([[0.3, -0.2], [0.0, 0.0], [1.0, -2.0]])
    tau = ct.step(0.0, q, dq, ref)
    np.testing.assert_allclose(arm.accel(0.0, q, dq, tau), [1.0, -2.0], atol=1e-12)


def test_controllers_never_import_plants():
    """Model-free means model-free: no module of tdcontrol.controllers imports plants."""
    root = Path(tc.__file__).parent / "controllers"
    for path in root.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [(node.module or "")] + [a.name for a in node.names]
            assert not any("plants" in name for name in names), f"{path.name} imports plants"
