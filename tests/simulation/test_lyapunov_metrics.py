"""The hypothesis of the paper's Lyapunov argument, K_i >= |delta_i| with delta = M_bar^-1 (h -
h_hat) (metrics.lyapunov_share, lyapunov_ratio_max): accumulated in the compiled loops (the
serial batch kernel and the SIMD lanes) with the bits metrics.summary computes from the log."""

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.cases import paper

LYAPUNOV = ("lyapunov_share", "lyapunov_ratio_max")
FULL_M_BAR = np.array([[0.05, 0.01], [0.01, 0.04]])


def _summary_values(res, name):
    return np.array([np.nan if x is None else x for x in res.metrics()[name]], dtype=float)


@pytest.mark.parametrize("law", ["antsm", "ntsm", "cntsm", "tdc"])
@pytest.mark.parametrize("M_bar", [0.05, FULL_M_BAR], ids=["diagonal", "full"])
def test_loop_accumulators_equal_summary_bit_for_bit(law, M_bar):
    arms = [paper.arm(m2=m) for m in (0.8, 1.0, 1.25)]
    ctrl = paper.controller(law, M_bar=M_bar)
    kw = dict(duration=0.6, disturbance=tc.SineDisturbance())
    lanes = tc.simulate_batch(arms, ctrl, paper.trajectory(3), lanes="exact", **kw)
    serial = tc.simulate_batch(arms, ctrl, paper.trajectory(3), lanes=False, **kw)
    for r, arm in enumerate(arms):
        res = tc.simulate(arm, ctrl, paper.trajectory(3), **kw)
        for name in LYAPUNOV:
            expect = _summary_values(res, name)
            np.testing.assert_array_equal(serial[name][r], expect, err_msg=name)
            np.testing.assert_array_equal(lanes[name][r], expect, err_msg=name)
    if law == "tdc":  # no switching term: no hypothesis to check
        assert np.isnan(serial.lyapunov_share).all() and np.isnan(lanes.lyapunov_ratio_max).all()
    else:
        assert np.all((serial.lyapunov_share > 0) & (serial.lyapunov_share <= 1))
        assert np.all(serial.lyapunov_ratio_max > 0)


def test_with_latency_and_sign_switching():
    """The serial kernel with a measurement delay (no lanes), ANTSM with sgn switching, and
    the model-based baseline (no TDE: NaN)."""
    kw = dict(duration=0.5, disturbance=tc.SineDisturbance(), measurement_delay=1)
    for ctrl in (paper.controller("antsm", switching="sign"),
                 paper.controller("antsm", M_bar=FULL_M_BAR), paper.controller("computed-torque")):
        batch = tc.simulate_batch([paper.arm(), paper.arm(m2=1.2)], ctrl, paper.trajectory(1),
                                  **kw)
        res = tc.simulate(paper.arm(m2=1.2), ctrl, paper.trajectory(1), **kw)
        for name in LYAPUNOV:
            np.testing.assert_array_equal(batch[name][1], _summary_values(res, name))
    assert np.isnan(batch.lyapunov_share).all()


def test_the_ratio_is_the_largest_delta_over_the_gain():
    res = paper.run(1, "antsm", duration=1.0)
    delta = np.linalg.solve(0.05 * np.eye(2), (res.h - res.h_hat).T).T
    m = res.metrics()
    np.testing.assert_allclose(m["lyapunov_ratio_max"], np.abs(delta).max(axis=0) / 2.0,
                               rtol=1e-14)
    np.testing.assert_array_equal(m["lyapunov_share"], np.mean(np.abs(delta) <= 2.0, axis=0))
