"""Sample rate as a first-class setting: L in seconds with a bound, default gains from dt."""

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.controllers import gains_for_dt, rescale_gains, scale_gains, time_scale_for_dt
from tdcontrol.controllers.gains import KNEE_DT, PAPER_DEFAULTS
from tdcontrol.errors import ParameterError

ANTSM_PAPER = {k: PAPER_DEFAULTS[k] for k in ("k", "a", "rho1", "rho2", "beta", "phi", "eta",
                                              "Delta", "K_min", "K_max")}


def test_L_defaults_to_one_sample_of_dt():
    for cls in (tc.TDC, tc.NTSM, tc.CNTSM, tc.ANTSM):
        ctrl = cls(2, dt=0.02)
        assert ctrl.L == 0.02 and ctrl.delay_samples == 1
    assert tc.ANTSM(2).L == 1e-3


def test_L_is_in_seconds_and_bounded():
    assert tc.TDC(2, dt=0.01, L=0.1).delay_samples == 10
    with pytest.raises(ParameterError) as info:
        tc.TDC(2, L=2)
    assert str(info.value) == ("TDC.L is in seconds and must be at most 10 sample periods "
                               "(0.01 s at dt = 0.001 s), got 2 s (2000 samples)")
    with pytest.raises(ParameterError, match=r"ANTSM.L is in seconds and must be at most 10 "):
        tc.ANTSM(2, dt=0.02, L=0.22)
    with pytest.raises(ParameterError, match=r"NTSM.L must be a whole number >= 1 of sample "
                                             r"periods \(dt = 0.02 s\), got 0.03 s"):
        tc.NTSM(2, dt=0.02, L=0.03)


def test_defaults_at_1_ms_are_the_papers_exactly():
    assert gains_for_dt("antsm", 1e-3) == {k: ANTSM_PAPER[k] for k in ANTSM_PAPER}
    assert gains_for_dt("tdc", 1e-3) == {"kp": 100.0, "kd": 20.0}
    p = tc.ANTSM(2).params()
    for key, value in ANTSM_PAPER.items():
        assert p[key] == [value, value]
    assert tc.paper.controller("antsm").params() == p


def test_time_scale_rule():
    assert time_scale_for_dt(1e-4) == 1.0 and time_scale_for_dt(KNEE_DT) == 1.0
    assert time_scale_for_dt(0.02) == pytest.approx(2.0)
    assert time_scale_for_dt(0.05) == pytest.approx(5.0)
    assert gains_for_dt("tdc", 0.02) == pytest.approx({"kp": 25.0, "kd": 10.0})
    ctrl = tc.TDC(2, dt=0.02)
    assert ctrl.params()["kp"] == pytest.approx([25.0, 25.0])
    # An explicit gain wins over the default.
    assert tc.TDC(2, dt=0.02, kp=7.0).params()["kp"] == [7.0, 7.0]


def test_scale_gains_formulas():
    g = scale_gains(ANTSM_PAPER, time_scale=2.0, error_scale=0.5)
    assert g["k"] == pytest.approx(1.0 * 0.5 ** (1 - 1.2) * 2.0**1.2)
    assert g["rho1"] == pytest.approx(2.0 / 4.0)
    assert g["rho2"] == pytest.approx(2.0 * 0.5 / 4.0)
    assert g["K_max"] == pytest.approx(10.0 * 0.5 / 4.0)
    assert g["eta"] == pytest.approx(20.0 * 0.5 / 8.0)
    assert g["phi"] == pytest.approx(0.025) and g["Delta"] == pytest.approx(0.001)
    assert g["a"] == 1.2 and g["beta"] == 0.5
    pd = scale_gains({"kp": [100.0, 50.0], "kd": 20.0, "M_bar": 0.3}, time_scale=10.0)
    assert pd["kp"] == pytest.approx([1.0, 0.5]) and pd["kd"] == pytest.approx(2.0)
    assert pd["M_bar"] == 0.3
    with pytest.raises(ParameterError, match="scale_gains: scaling k needs the exponent a"):
        scale_gains({"k": 1.0}, time_scale=2.0)
    with pytest.raises(ParameterError, match=r"scale_gains.time_scale must be > 0, got -1"):
        scale_gains({}, time_scale=-1)


def test_rescale_identities():
    g = dict(ANTSM_PAPER)
    assert rescale_gains(g, 0.02, 0.02) == g
    # Below the knee the rate does not change the gains.
    assert rescale_gains(g, 1e-3, 5e-3) == g
    there = rescale_gains(g, 1e-3, 0.05)
    back = rescale_gains(there, 0.05, 1e-3)
    for key in g:
        assert back[key] == pytest.approx(g[key], rel=1e-12)
    # Composition: 1 ms -> 20 ms -> 50 ms is 1 ms -> 50 ms.
    two = rescale_gains(rescale_gains(g, 1e-3, 0.02), 0.02, 0.05)
    for key in g:
        assert two[key] == pytest.approx(there[key], rel=1e-12)
    # The closed loop of eq. (15) is invariant: k^(1/a) has the unit of time, so
    # k^(1/a) * rho1^(1/2) stays put.
    assert there["k"] ** (1 / 1.2) * np.sqrt(there["rho1"]) == pytest.approx(
        g["k"] ** (1 / 1.2) * np.sqrt(g["rho1"]))


def test_tdc_gains_follow_the_tdes_bandwidth_and_the_sliding_laws_do_not():
    from tdcontrol.controllers.gains import PAPER_BANDWIDTH, time_scale_for_dt

    assert time_scale_for_dt(0.01, tde_bandwidth=2.0) == pytest.approx(PAPER_BANDWIDTH / 2.0)
    assert time_scale_for_dt(0.02, tde_bandwidth=100.0) == 2.0  # the rate rule dominates
    assert time_scale_for_dt(0.001, tde_bandwidth=float("inf")) == 1.0
    assert gains_for_dt("tdc", 0.01, tde_bandwidth=2.0) == {"kp": 4.0, "kd": 4.0}
    for name in ("ntsm", "cntsm", "antsm"):
        assert gains_for_dt(name, 0.01, tde_bandwidth=2.0) == gains_for_dt(name, 0.01)
    with pytest.raises(ParameterError, match="tde_bandwidth"):
        time_scale_for_dt(0.01, tde_bandwidth=0.0)


@pytest.mark.slow
def test_tdc_with_the_tdes_bandwidth_is_stable_where_the_rate_rule_diverges():
    """Case 1 with the paper's M_bar = 0.05 I: at 100 Hz the rate rule's TDC (the paper's
    bandwidth) is faster than its TDE and diverges; with the TDE's bandwidth from the
    analysis it completes at 1 kHz, 200 Hz, 100 Hz and 50 Hz."""
    from tdcontrol.analysis import loop_poles
    from tdcontrol.cases import paper

    arm = paper.arm()
    rate_only = paper.run(1, "tdc", dt=0.01, L=0.01, substeps=1, **gains_for_dt("tdc", 0.01))
    assert rate_only.status != "ok"
    for dt in (1e-3, 5e-3, 1e-2, 2e-2):
        bandwidth = loop_poles(arm, 0.05, dt=dt, n_samples=300).bandwidth(dt)
        gains = gains_for_dt("tdc", dt, tde_bandwidth=bandwidth)
        res = paper.run(1, "tdc", dt=dt, L=dt, substeps=max(1, round(0.01 / dt)), **gains)
        assert res.status == "ok", (dt, res.message)
        assert max(res.metrics()["rmse"]) < 1.5
