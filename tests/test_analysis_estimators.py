"""The sampled TDE loop with the controllers' estimators (analysis with velocity="kalman",
filtered_tde=True; velocity="levant" refused), against the estimator's code, the controller's
kernel and closed-loop simulations of the two-link arm."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import analysis as A
from tdcontrol.cases import paper
from tdcontrol.controllers import estimators as EST
from tdcontrol.controllers import kernels as K
from tdcontrol.errors import ParameterError

DT = 1e-3
#: The Kalman filter at lambda = jerk_psd dt^5 / noise_std^2 = 0.1 (the default is 1).
RATIO_01 = {"noise_std": 1e-3, "jerk_psd": 1e8}


# ----------------------------------------------------------------------------------------------
# the estimator's linear form against its code


@pytest.mark.parametrize("options", [None, RATIO_01, {"noise_std": 1e-4, "jerk_psd": 1e6},
                                     {"noise_std": 1e-3, "jerk_psd": 1e12}])
def test_kalman_acceleration_is_an_all_pole_filter_of_the_second_difference(options):
    # ddq_hat = K_ddq (1 - z^-1)^2 q / D(z^-1), D = det(I - (I - K H) F z^-1), with the gain
    # and D the analysis takes, against kalman_update (the kernel's code) seeded at rest.
    s = A.loop_settings("kalman", dt=DT, velocity_options=options)
    g = s.kalman_gains[0]
    c = A._kalman_denominator(g)
    gain = np.array(g) / [1.0, DT, DT * DT]  # back to physical units
    # A slow motion and white noise, as measured; small positions keep the filter's own
    # rounding (about eps |q| K_ddq per sample) below the tolerance.
    rng = np.random.default_rng(1)
    t = np.arange(3000) * DT
    q = 0.01 * np.sin(2.0 * np.pi * 1.3 * t) + 1e-5 * rng.normal(size=t.size)
    x = (q[0], 0.0, 0.0)
    ref = np.empty(q.size)
    for k in range(q.size):
        x = EST.kalman_update(*x, q[k], *gain, DT, 0.0)
        ref[k] = x[2]
    d2 = np.diff(np.concatenate([[q[0], q[0]], q]), 2)
    a = np.zeros(q.size + 3)
    for k in range(q.size):
        a[k + 3] = gain[2] * d2[k] - c[1] * a[k + 2] - c[2] * a[k + 1] - c[3] * a[k]
    np.testing.assert_allclose(a[3:], ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


def test_kalman_settings_take_the_controllers_gain_and_defaults(monkeypatch):
    # The defaults are estimators.py's: the gain the controller runs with, scaled by dt.
    ctrl = tc.TDC(2, velocity="kalman")
    s = A.loop_settings("kalman", dt=DT, n=2)
    rows = ctrl.gains[[K.G_V0, K.G_V1, K.G_V2]] * np.array([[1.0], [DT], [DT * DT]])
    np.testing.assert_allclose(np.array(s.kalman_gains).T, rows, rtol=1e-12)
    assert s.velocity_options == ctrl.velocity_options
    # Without dt the default ratio gives the same gain (it depends on the ratio alone).
    np.testing.assert_allclose(A.loop_settings("kalman").kalman_gains[0], s.kalman_gains[0],
                               rtol=1e-10)
    assert A.loop_settings("kalman").velocity_options["jerk_psd"] is None
    # The analysis follows the module's default ratio, not a copy of it.
    monkeypatch.setattr(EST, "KALMAN_RATIO", 0.1)
    assert A.critical_mu(velocity="kalman") == pytest.approx(
        A.critical_mu(velocity="kalman", velocity_options=RATIO_01, dt=DT), rel=1e-6)


def _kernel_run(M, b, M_bar, steps, d, **estimator):
    """The controller's kernel (TDC without an outer loop: kp = kd ~ 0, reference 0) on an
    exactly sampled inertia ``M`` (constant; with damping ``b`` per joint, ``M`` diagonal),
    the torque held ``d`` samples late; from ``dq(0) = (0.3, -0.5)`` at rest otherwise. The
    plant velocity per sample, shape (steps, 2)."""
    ctrl = tc.TDC(2, kp=1e-300, kd=1e-300, M_bar=M_bar, dt=DT, **estimator)
    q, dq = np.array([0.01, -0.02]), np.array([0.3, -0.5])
    ref, taus, out = np.zeros((3, 2)), [], []
    m = np.diag(M)
    for k in range(steps):
        out.append(dq.copy())
        taus.append(ctrl.step(k * DT, q, None, ref).copy())
        u = taus[k - d] if k >= d else np.zeros(2)
        if b is None:
            a = np.linalg.solve(M, u)
            q, dq = q + DT * dq + 0.5 * DT * DT * a, dq + DT * a
        else:  # M dq' = u - b dq per joint, exactly
            lam = np.asarray(b) / m
            e = np.exp(-lam * DT)
            psi = (1.0 - e) / lam
            q, dq = q + psi * dq + (DT - psi) / lam * u / m, e * dq + psi * u / m
    return np.array(out)


def _matrix_run(M, b, M_bar, steps, d, velocity="difference", **kw):
    s = A.loop_settings(velocity, d, dt=DT, n=2, **kw)
    B = np.zeros((2, 2)) if b is None else np.diag(b)
    T = A._loop_matrices(M[None], np.asarray(M_bar, dtype=float), B, s)[0]
    X = np.zeros(T.shape[0])
    X[:2] = [0.3, -0.5]  # dq(0); q(0) - q(-1) = 0 and every history at rest
    out = []
    for _ in range(steps):
        out.append(X[:2].copy())
        X = T @ X
    return np.array(out)


LOOPS = [dict(velocity="kalman"),
         dict(velocity="kalman", velocity_options={"noise_std": 1e-3,
                                                   "jerk_psd": [1e8, 3e10]}),
         dict(velocity="kalman", accel_cutoff=40.0),
         dict(velocity="kalman", accel_cutoff=40.0, filtered_tde=True, L=2e-3),
         dict(accel_cutoff=40.0, filtered_tde=True),
         dict(accel_cutoff=40.0, filtered_tde=True, L=3e-3)]


@pytest.mark.parametrize("estimator", LOOPS)
@pytest.mark.parametrize("d", [0, 2])
def test_loop_matrices_replay_the_controllers_kernel(estimator, d):
    # The closed loop of the analysis, iterated, is the kernel's loop sample for sample:
    # the estimator, the low-pass, the filtered TDE, L and the latency as the kernel runs them.
    M = np.array([[2.0, 0.3], [0.3, 0.5]])
    M_bar = np.array([[0.6, 0.1], [0.1, 0.2]])
    ref = _kernel_run(M, None, M_bar, 600, d, **estimator)
    got = _matrix_run(M, None, M_bar, 600, d, **estimator)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    # Damped (diagonal, so that the reference plant is exact per joint; a stable loop, so
    # that the rounding of the two zero-order holds does not grow): the same.
    Md, Mb = np.diag([2.0, 0.5]), np.diag([0.3, 0.08])
    ref = _kernel_run(Md, [0.4, 0.9], Mb, 300, d, **estimator)
    got = _matrix_run(Md, [0.4, 0.9], Mb, 300, d, **estimator)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("estimator", LOOPS[:1] + LOOPS[2:])
def test_polynomials_match_the_loop_matrices(estimator):
    # The per-direction polynomials of an undamped arm and the state-space model in the limit
    # of no damping: the same radii (the general matrices also reproduce the old ones).
    arm = paper.arm()
    for d in (0, 2):
        exact = A.loop_poles(arm, 0.05, latency_samples=d, dt=DT, damping=1e-12,
                             n_samples=20, **estimator)
        poly = A.loop_poles(arm, 0.05, latency_samples=d, dt=DT, damping=0.0, n_samples=20,
                            **estimator)
        assert exact.damped and not poly.damped
        np.testing.assert_allclose(exact.radii, poly.radii, atol=1e-9)
    Ms = np.stack([arm.mass_matrix(q) for q in A.sample_configurations(arm, 8)])
    for velocity in ("difference", "measured"):
        s = A.loop_settings(velocity, 1, dt=DT, accel_cutoff=60.0, L=2e-3)
        for B in (np.zeros((2, 2)), np.diag([0.5, 2.0])):
            old = np.abs(np.linalg.eigvals(A._loop_matrices(Ms, 0.05 * np.eye(2), B, s)))
            new = np.abs(np.linalg.eigvals(A._general_loop_matrices(Ms, 0.05 * np.eye(2), B,
                                                                    s)))
            k = old.shape[1]  # the general form has two more states, at z = 0
            np.testing.assert_allclose(np.sort(new)[:, -k:], np.sort(old), atol=1e-9)
            assert np.all(np.sort(new)[:, :-k] < 1e-6)


def test_critical_values_of_the_estimators():
    kalman = [A.critical_mu(d, velocity="kalman") for d in range(4)]
    np.testing.assert_allclose(kalman, [0.885, 0.562, 0.418, 0.332], atol=1e-3)
    assert A.critical_mu(velocity="kalman", velocity_options=RATIO_01,
                         dt=DT) == pytest.approx(0.585, abs=1e-3)
    assert A.critical_mu(velocity="kalman", velocity_options={"noise_std": 1e-3,
                                                              "jerk_psd": 1e10},
                         dt=DT) == pytest.approx(1.292, abs=1e-3)
    # The filtered TDE with L = dt is the plain TDE at alpha mu without the filter's lag.
    alpha = 1.0 - math.exp(-2.0 * math.pi * 100.0 * DT)
    for velocity in ("difference", "measured", "kalman"):
        for d in (0, 1):
            assert A.critical_mu(d, velocity=velocity, alpha=alpha, filtered_tde=True) == (
                pytest.approx(A.critical_mu(d, velocity=velocity) / alpha, rel=1e-8))
    # Its polynomial: (1 - z^-1) + mu alpha z^-(d+1) (1 + z^-1) / 2 with differences.
    np.testing.assert_allclose(A.characteristic_polynomial(0.4, 1, alpha=alpha,
                                                           filtered_tde=True),
                               [1.0, -1.0, 0.2 * alpha, 0.2 * alpha])
    # The Kalman filter's: (1 - z^-1) D(z^-1) + mu g_2 z^-1 (1 + z^-1) / 2, D of degree 3
    # (z times it: the empty low-pass leaves a root at 0).
    g = A.loop_settings("kalman").kalman_gains[0]
    p = A.characteristic_polynomial(0.5, velocity="kalman")
    expected = np.convolve([1.0, -1.0, 0.0], A._kalman_denominator(g))
    expected[1:3] += 0.5 * g[2] * 0.5
    np.testing.assert_allclose(p, expected, atol=1e-15)


def test_difference_and_measured_are_unchanged():
    # The published values, and figures pinned from before the estimators were modelled.
    assert A.critical_mu(0) == pytest.approx(2.0, rel=1e-9)
    np.testing.assert_allclose([A.critical_mu(d) for d in range(6)],
                               [2.0, 0.828, 0.536, 0.398, 0.317, 0.263], atol=1e-3)
    np.testing.assert_allclose([A.critical_mu(d, velocity="measured") for d in range(6)],
                               [2.0, 1.0, 0.618, 0.445, 0.347, 0.285], atol=1e-3)
    assert A.critical_mu(1, L_samples=2, alpha=0.3) == pytest.approx(1.0214603908689425e-06,
                                                                     rel=1e-9)
    assert A.characteristic_polynomial(0.37, 3, L_samples=2, alpha=0.6).tolist() == [
        1.0, -0.4, -1.0, 0.4, 0.0, 0.111, 0.111]
    arm = paper.arm()
    s = A.suggest_M_bar(arm, n_samples=80, latency_samples=1, dt=DT)
    np.testing.assert_allclose(s.M_bar, [0.34185999556235935, 0.05177115957698243],
                               rtol=1e-12)
    assert s.spectral_radius == pytest.approx(0.9512701167890427, rel=1e-12)
    np.testing.assert_allclose(A.suggest_M_bar(arm, n_samples=80, velocity="measured").M_bar,
                               [0.7745291637828153, 0.11692920206431678], rtol=1e-12)
    lp = A.loop_poles(arm, [0.08, 0.03], latency_samples=2, dt=DT, damping=0.5, n_samples=40)
    np.testing.assert_allclose(lp.radii[:3], [0.9762339969301381, 0.9483793628166902,
                                              0.9456829173479616], rtol=1e-12)
    lp = A.loop_poles(arm, [0.08, 0.03], velocity="measured", dt=DT, accel_cutoff=60.0,
                      n_samples=40)
    np.testing.assert_allclose(lp.radii[:3], [0.9744959740014945, 0.9417623073051413,
                                              0.9382417047710733], rtol=1e-12)
    dm = A.delay_margin(arm, 0.05, dt=DT, n_samples=60)
    assert dm.samples == 3
    np.testing.assert_allclose(dm.radii, [0.9883525969608883, 0.9882256790355206,
                                          0.988094331378562, 0.9879582693538298,
                                          1.011807106392276], rtol=1e-12)


# ----------------------------------------------------------------------------------------------
# what is refused


ANALYSES = [
    ("loop_settings", lambda **kw: A.loop_settings(**kw)),
    ("characteristic_polynomial", lambda **kw: A.characteristic_polynomial(0.5, **kw)),
    ("critical_mu", lambda **kw: A.critical_mu(**kw)),
    ("loop_poles", lambda **kw: A.loop_poles(paper.arm(), 0.05, n_samples=3, **kw)),
    ("delay_margin", lambda **kw: A.delay_margin(paper.arm(), 0.05, dt=DT, n_samples=3, **kw)),
    ("suggest_M_bar", lambda **kw: A.suggest_M_bar(paper.arm(), n_samples=3, **kw)),
    ("acceleration_poles", lambda **kw: A.acceleration_poles(paper.arm(), 0.05, n_samples=3,
                                                             **kw)),
]


@pytest.mark.parametrize("own, call", ANALYSES, ids=[a[0] for a in ANALYSES])
def test_levant_is_refused_with_the_reason(own, call):
    with pytest.raises(ParameterError) as err:
        call(velocity="levant")
    e = err.value
    assert (e.owner, e.name, e.value) == (own, "velocity", "levant")
    msg = str(e)
    assert msg.startswith(f"{own}.velocity must be one of 'difference', 'measured', 'kalman'")
    assert "got 'levant'" in msg and "nonlinear" in msg and "no linearisation" in msg
    # An unknown name is still the plain choice error, with its hint.
    with pytest.raises(ParameterError, match="did you mean 'kalman'"):
        call(velocity="kalmann")


def test_options_are_checked_as_the_controllers_check_them():
    with pytest.raises(ParameterError, match="velocity_options applies to velocity='kalman'"):
        A.loop_settings("difference", velocity_options={"noise_std": 1e-3})
    with pytest.raises(ParameterError, match=r"jerk_psd'\] needs dt"):
        A.critical_mu(velocity="kalman", velocity_options={"jerk_psd": 1e8})
    with pytest.raises(ParameterError, match="unknown option 'L'"):
        A.loop_settings("kalman", velocity_options={"L": 10.0})
    with pytest.raises(ParameterError, match="noise_std"):
        A.loop_settings("kalman", dt=DT, velocity_options={"noise_std": -1.0})
    with pytest.raises(ParameterError, match="filtered_tde=True needs accel_cutoff") as err:
        A.loop_poles(paper.arm(), 0.05, dt=DT, filtered_tde=True, n_samples=3)
    assert err.value.name == "filtered_tde"
    # Per joint: a gain that differs between joints takes the state-space path.
    arm = paper.arm()
    both = A.loop_poles(arm, 0.05, dt=DT, velocity="kalman", damping=0.0, n_samples=10,
                        velocity_options={"noise_std": 1e-3, "jerk_psd": [1e8, 1e8]})
    mixed = A.loop_poles(arm, 0.05, dt=DT, velocity="kalman", damping=0.0, n_samples=10,
                         velocity_options={"noise_std": 1e-3, "jerk_psd": [1e8, 1e10]})
    assert not both.damped and not mixed.damped
    assert not np.allclose(both.radii, mixed.radii)


# ----------------------------------------------------------------------------------------------
# the predicted bound against the simulated loop


Q0 = np.array([0.3, 0.9])


def _bound(arm, M0, **kw):
    """The scale ``c`` of ``M_bar = c M(q0)`` where the predicted loop at ``q0`` (the arm's
    damping included) becomes unstable."""
    box = np.stack([Q0, Q0], axis=1)
    lo, hi = 0.05, 3.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        stable = A.loop_poles(arm, mid * M0, dt=DT, n_samples=1, bounds=box,
                              **kw).spectral_radius < 1.0
        lo, hi = (mid, hi) if stable else (lo, mid)
    return lo


def _increments(arm, M_bar, **kw):
    """The largest torque increment [N m] in the second half-second and the last of 2 s of
    the set point ``q0`` (TDC without an outer loop), or inf when the run diverged."""
    ctrl = tc.TDC(2, kp=1e-300, kd=1e-300, M_bar=M_bar, dt=DT, **kw)
    res = tc.simulate(arm, ctrl, tc.trajectories.Sinusoid(0.0, 0.5, 0.0, Q0, n=2),
                      duration=2.0, dt=DT)
    if res.status != "ok":
        return math.inf, math.inf
    dtau = np.abs(np.diff(res.tau, axis=0))
    return float(dtau[500:1000].max()), float(dtau[-500:].max())


@pytest.mark.parametrize("options, critical", [(None, 0.885), (RATIO_01, 0.585)])
def test_predicted_bound_is_where_the_simulated_arm_goes_unstable(options, critical):
    # The two-link arm at a set point with M_bar = c M(q0), so every mu is c there. Coulomb
    # friction left out (Fc = 0): at rest it holds the unstable loop in a limit cycle. The
    # bound, with the arm's viscous damping, is the undamped critical mu to 0.2 %; at 4 %
    # below it the torque's oscillation dies out, at 4 % above it grows or the run diverges
    # (measured: 1.2 % and 1.8 % below the bound are still stable, 2 % above diverge).
    arm = tc.TwoLinkArm(Fc=0.0)
    M0 = arm.mass_matrix(Q0)
    kw = {"velocity": "kalman", "velocity_options": options}
    c = _bound(arm, M0, **kw)
    assert c == pytest.approx(critical, rel=3e-3)
    early, late = _increments(arm, 0.96 * c * M0, **kw)
    assert late < 1e-2 * early
    early, late = _increments(arm, 1.04 * c * M0, **kw)
    assert not math.isfinite(late) or late > 100.0 * early


def test_suggested_M_bar_is_chosen_for_the_kalman_loop():
    # The differences' M_bar is unstable with the Kalman filter; the one chosen for it keeps
    # its largest mu at 3/4 of the filter's limit and runs.
    arm = paper.arm()
    kw = {"dt": DT, "n_samples": 100, "bounds": np.radians([[-40, 40], [-40, 40]])}
    for_differences = A.suggest_M_bar(arm, **kw)
    assert for_differences.loop.stable
    assert not A.loop_poles(arm, for_differences.M_bar, velocity="kalman", **kw).stable
    sug = A.suggest_M_bar(arm, velocity="kalman", **kw)
    assert sug.loop.stable and sug.loop.settings.velocity == "kalman"
    assert sug.gain_margin == pytest.approx(4.0 / 3.0, rel=1e-3)
    assert A.delay_margin(arm, sug.M_bar, velocity="kalman", dt=DT, n_samples=100,
                          bounds=kw["bounds"]).samples == 0
    res = tc.simulate(arm, tc.TDC(2, M_bar=sug.M_bar, dt=DT, velocity="kalman"),
                      paper.trajectory(1), duration=2.0, dt=DT)
    assert res.ok and max(res.metrics()["rmse"]) < math.radians(0.5)
