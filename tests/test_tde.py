"""The offline TDE of tdcontrol.tde against the controllers' own estimate."""

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import tde
from tdcontrol.cases import paper


@pytest.mark.parametrize("overrides", [{}, {"L": 3e-3}, {"accel_cutoff": 50.0},
                                       {"M_bar": [0.04, 0.06]}])
def test_offline_estimate_equals_the_controller_h_hat(overrides):
    res = paper.run(1, "antsm", duration=1.0, **overrides)
    ctrl = paper.controller("antsm", **overrides)
    h_hat = tde.estimate(res.q, res.tau, 1e-3, ctrl.M_bar, L=ctrl.L,
                         accel_cutoff=ctrl.accel_cutoff)
    np.testing.assert_allclose(h_hat, res.h_hat, rtol=0, atol=1e-9)


def test_measured_velocity_path():
    res = paper.run(1, "cntsm", duration=0.5, velocity="measured")
    h_hat = tde.estimate(res.q, res.tau, 1e-3, 0.05, dq=res.dq)
    np.testing.assert_allclose(h_hat, res.h_hat, rtol=0, atol=1e-9)


def test_exact_on_a_double_integrator():
    # M_bar ddq + h0 = tau with h0 constant and exact velocities: h_hat = h0 after one sample.
    dt, h0, M = 1e-3, np.array([2.0, -1.0]), 0.3
    rng = np.random.default_rng(0)
    tau = h0 + rng.normal(size=(50, 2))
    ddq = (tau - h0) / M
    dq = np.vstack([np.zeros(2), np.cumsum(ddq[:-1] * dt, axis=0)])
    q = np.vstack([np.zeros(2), np.cumsum(dq[:-1] * dt + 0.5 * ddq[:-1] * dt**2, axis=0)])
    h_hat = tde.estimate(q, tau, dt, M, dq=dq)
    np.testing.assert_allclose(h_hat[1:], np.broadcast_to(h0, (49, 2)), atol=1e-9)
    np.testing.assert_array_equal(h_hat[0], 0.0)  # tau(-1) = 0, ddq(-1) = 0


def test_validation():
    with pytest.raises(tc.ShapeError, match=r"^tde.estimate.tau: expected shape \(3, 2\)"):
        tde.estimate(np.zeros((3, 2)), np.zeros((4, 2)), 1e-3, 0.05)
    with pytest.raises(tc.ParameterError, match=r"^tde.estimate.L must be a whole number"):
        tde.estimate(np.zeros((3, 2)), np.zeros((3, 2)), 1e-3, 0.05, L=1.5e-3)
