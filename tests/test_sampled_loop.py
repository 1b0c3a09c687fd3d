"""The sampled loop at a low rate: suggest_M_bar's pole criterion keeps a near-constant-inertia
arm off its torque limits at 50 Hz, where the former continuous-time rule (M_bar scaled up to
the boundary 1 - margin, close to 2 M) made it chatter at them."""

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.analysis import acceleration_poles, suggest_M_bar

LIMIT = np.array([120.0, 10.0])  # [N m], about twice the static load of joint 1


@pytest.fixture(scope="module")
def near_constant_arm():
    # A heavy first link and a light second one: M(q) varies by a few percent.
    return tc.TwoLinkArm(m1=5.0, m2=0.1, Fv=0.5, Fc=0.2)


def _saturation(arm, cls, M_bar):
    traj = tc.trajectories.Sinusoid([0.4, 0.6], [0.25, 0.3], offset=[0.3, 0.2])
    ctrl = cls(2, dt=0.02, M_bar=M_bar, tau_max=LIMIT)
    res = tc.simulate(arm, ctrl, traj, duration=8.0, dt=0.02, substeps=20)
    assert res.ok
    return float(np.mean(np.abs(res.tau) >= LIMIT - 1e-9)), max(res.metrics()["rmse_after_1s"])


@pytest.mark.parametrize("cls", [tc.TDC, tc.ANTSM])
def test_suggested_M_bar_keeps_saturation_near_zero_at_50_hz(near_constant_arm, cls):
    sug = suggest_M_bar(near_constant_arm, n_samples=300)
    assert sug.ok and -0.5 <= sug.poles[0] and sug.poles[1] < 0.5
    sat, rmse = _saturation(near_constant_arm, cls, sug.M_bar)
    assert sat < 0.005
    # The former rule's choice: the same profile scaled until the continuous measure reaches
    # 0.98, i.e. about 1.96 M, a pole near -0.96.
    old = 1.96 * np.asarray(sug.M_bar)
    assert acceleration_poles(near_constant_arm, old, n_samples=300)[0] < -0.9
    sat_old, rmse_old = _saturation(near_constant_arm, cls, old)
    assert sat_old > 0.2
    assert rmse < rmse_old / 3
