"""Sizes and counts are bounded before anything is allocated or compiled: an absurd value is a
ParameterError naming the parameter and the bound, never an OverflowError, a MemoryError or a
run that reports "ok" without integrating."""

import re

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import _validate as v
from tdcontrol.errors import ParameterError

ARM = tc.TwoLinkArm()
TRAJ = tc.Sinusoid(amplitude=0.1, frequency=0.5, n=2)


def sim(**kw):
    kw.setdefault("duration", 0.01)
    return tc.simulate(ARM, tc.ANTSM(2), TRAJ, **kw)


@pytest.mark.parametrize(("make", "message"), [
    (lambda: tc.ANTSM(2, k=10**400),
     "ANTSM.k must hold numbers within the float64 range (magnitude < 1.8e308), got an integer "
     "of 401 digits"),
    (lambda: tc.ANTSM(10**400), "ANTSM.n must be an integer in [1, 1000], got an integer of 401 "
     "digits"),
    (lambda: tc.ANTSM(100000), "ANTSM.n must be an integer in [1, 1000], got 100000"),
    (lambda: tc.TDC(5000), "TDC.n must be an integer in [1, 1000], got 5000"),
    (lambda: tc.ANTSM(2, L=1e6), "ANTSM.L is in seconds and must be at most 10 sample periods "
     "(0.01 s at dt = 0.001 s), got 1e+06 s (1e+09 samples)"),
    (lambda: tc.ANTSM(2, dt=1e-12, L=1e-3), "ANTSM.L is in seconds and must be at most 10 "
     "sample periods (1e-11 s at dt = 1e-12 s), got 0.001 s (1e+09 samples)"),
    (lambda: tc.ANTSM(2, L=1e300, dt=1e-300), "ANTSM.L is in seconds and must be at most 10 "
     "sample periods (1e-299 s at dt = 1e-300 s), got 1e+300 s (inf samples)"),
    (lambda: tc.ANTSM(2, dt=10**400), "ANTSM.dt must be finite and > 0, got an integer of 401 "
     "digits"),
    (lambda: sim(duration=10**400), "simulate.duration must be finite and > 0, got an integer "
     "of 401 digits"),
    (lambda: sim(duration=1e300), "simulate.duration must be at most 2**53 samples "
     "(dt = 0.001 s), got 1e+300"),
    (lambda: sim(substeps=2**63), "simulate.substeps must be an integer in [1, 10000], got "
     "9223372036854775808"),
    (lambda: sim(duration=1e6), "simulate.duration = 1e+06 needs 216 GiB of arrays "
     "(1000000001 samples x 2 joints, 0 disturbance stages), more than the limit of 4 GiB; "
     "shorten duration, raise dt or lower substeps"),
    (lambda: tc.simulate_batch(ARM, [tc.ANTSM(2)] * 3, TRAJ, duration=1e5),
     "simulate_batch.duration = 100000 needs 15.6 GiB of arrays (3 runs x 100000001 samples x 2 "
     "joints, 0 disturbance stages), more than the limit of 4 GiB"),
    (lambda: tc.Sinusoid(amplitude=0.1, frequency=1.0, n=10**6),
     "Sinusoid.n must be an integer in [1, 1000], got 1000000"),
])
def test_absurd_sizes_are_parameter_errors(make, message):
    with pytest.raises(ParameterError, match="^" + re.escape(message)):
        make()


def test_a_callable_disturbance_on_a_huge_stage_grid_is_refused_before_it_is_sampled():
    calls = []

    def dist(t):
        calls.append(t)
        return np.zeros(2)

    with pytest.raises(ParameterError, match=r"^simulate\.duration = 1000 needs 447 GiB .* "
                       r"20000000001 disturbance stages"):
        sim(duration=1000.0, substeps=10000, disturbance=tc.CallableDisturbance(dist))
    assert calls == []


def test_bounds_are_exactly_inclusive():
    assert v.check_joints("X", v.MAX_JOINTS) == v.MAX_JOINTS
    assert v.check_substeps("X", v.MAX_SUBSTEPS) == v.MAX_SUBSTEPS
    ctrl = tc.ANTSM(1, L=v.MAX_DELAY_SAMPLES * 1e-3)
    assert ctrl.delay_samples == v.MAX_DELAY_SAMPLES
    with pytest.raises(ParameterError, match=r"ANTSM\.L is in seconds and must be at most 10 "):
        tc.ANTSM(1, L=(v.MAX_DELAY_SAMPLES + 1) * 1e-3)


def test_a_run_at_the_substep_bound_integrates():
    res = sim(duration=0.002, substeps=v.MAX_SUBSTEPS)
    assert res.ok and res.q.shape == (3, 2)
    assert not np.array_equal(res.q[-1], res.q[0])


def test_sweeps_and_monte_carlo_draws_are_bounded_before_their_lists_are_built():
    from tdcontrol.studies import sweep

    params = ["eta", "rho1", "rho2", "K_max", "k", "beta", "phi", "Delta", "a", "K0"]
    with pytest.raises(ParameterError, match=r"^SweepSpec\.n_runs must be an integer in "
                       r"\[1, 10000000\], got 10000000000$"):
        sweep.SweepSpec.from_dict({"fixed": {"duration": 0.01},
                                   "grid": {k: [1.0] * 10 for k in params}})
    with pytest.raises(ParameterError, match=r"^SweepSpec\.n_runs must be an integer in "
                       r"\[1, 10000000\], got 1000000000000$"):
        sweep.SweepSpec.from_dict({"fixed": {"duration": 0.01}, "grid": {"eta": [1.0]},
                                   "monte_carlo": {"runs": 10**12}})
    with pytest.raises(ParameterError, match=r"^draw_scenarios\.n must be an integer in "
                       r"\[1, 10000000\], got 1000000000$"):
        sweep.draw_scenarios(10**9)
