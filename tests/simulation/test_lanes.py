"""The SIMD-lanes batch kernel: bit for bit the run-by-run batch (every metric, status, message
and sample count, diverged runs included) for every law and option it accepts, with the sine
and cosine of ``tdcontrol._trig`` (tests/test_trig.py); batches it cannot run refused by name
or sent the run-by-run way; its lane loops compiled to packed instructions."""

import math
import platform
import re

import numba
import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import _trig
from tdcontrol.cases import paper
from tdcontrol.errors import ParameterError
from tdcontrol.simulation import _lanes
from tdcontrol.simulation.batch import METRICS, simulate_batch

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow

WINDOWS = {"early": (0.1, 0.3), "late": (0.45, 0.6)}


def _assert_same(a, b):
    """Every per-run output of two batches, bit for bit (NaN where the other has NaN)."""
    for name in METRICS:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    for label in b.windows:
        np.testing.assert_array_equal(a.windows[label], b.windows[label], err_msg=label)
    assert list(a.status) == list(b.status)
    assert a.message == b.message
    np.testing.assert_array_equal(a.n_samples, b.n_samples)


def _both(*args, **kw):
    lanes = simulate_batch(*args, lanes="exact", **kw)
    runs = simulate_batch(*args, lanes=False, **kw)
    assert lanes.settings["lanes"] == "exact" and runs.settings["lanes"] is None
    return lanes, runs


def _runs(n_runs):
    """Runs that differ in every per-run input the lanes take: tip mass, a payload attached
    mid-run, friction, gains, disturbance amplitude and phase (joints sharing or not)."""
    arms = [paper.arm(m2=0.8 + 0.04 * r, Fc=5.0 - 0.1 * r,
                      payload=0.3 if r % 3 == 0 else 0.0, payload_time=0.25)
            for r in range(n_runs)]
    dists = [tc.SineDisturbance(1.0 + 0.05 * r, 0.5, 0.3 * r) if r % 4 else
             tc.SineDisturbance([1.2, 0.4], 0.5, [0.1 * r, 1.0]) for r in range(n_runs)]
    return arms, dists


CONTROLLERS = {
    "antsm": lambda r: paper.controller("antsm", eta=30.0 + r, K_max=4.0 + 0.1 * r),
    "antsm-sign": lambda r: paper.controller("antsm", switching="sign"),
    "cntsm": lambda r: paper.controller("cntsm", rho1=2.0 + 0.1 * r),
    "ntsm": lambda r: paper.controller("ntsm"),
    "tdc": lambda r: paper.controller("tdc"),
    "antsm-L2-filtered": lambda r: paper.controller("antsm", L=0.002, accel_cutoff=60.0),
}


@pytest.mark.parametrize("law", sorted(CONTROLLERS))
def test_lanes_equal_the_run_by_run_batch_bit_for_bit(law):
    """A full block of lanes and a padded block of three runs."""
    n_runs = _lanes.LANES + 3
    arms, dists = _runs(n_runs)
    ctrls = [CONTROLLERS[law](r) for r in range(n_runs)]
    lanes, runs = _both(arms, ctrls, paper.trajectory(1), duration=0.6, disturbance=dists,
                        noise=tc.MeasurementNoise(3e-3), seed=list(range(n_runs)),
                        windows=WINDOWS)
    assert runs.ok.all()
    _assert_same(lanes, runs)


@pytest.mark.parametrize("velocity, variant", [("difference", "A"), ("measured", "A"),
                                               ("difference", "B"), ("difference", None)])
def test_lanes_take_every_velocity_source_and_noise_variant(velocity, variant):
    noise = None if variant is None else tc.MeasurementNoise(3e-3, variant)
    arms, dists = _runs(9)
    lanes, runs = _both(arms, paper.controller("antsm"), paper.trajectory(2), duration=0.3,
                        disturbance=None if variant is None else dists, noise=noise,
                        seed=7, velocity=velocity)
    _assert_same(lanes, runs)


def test_monte_carlo_of_the_paper_in_lanes_is_the_run_by_run_one():
    lanes = paper.monte_carlo(1, "antsm", 16, duration=1.2, lanes="exact", threads=1)
    runs = paper.monte_carlo(1, "antsm", 16, duration=1.2, lanes=False)
    _assert_same(lanes, runs)
    threaded = paper.monte_carlo(1, "antsm", 16, duration=1.2)  # default: lanes, all threads
    assert threaded.settings["lanes"] == "exact"
    assert threaded.settings["threads"] == numba.get_num_threads()
    _assert_same(threaded, runs)


TAU_MAX = 40.0


def test_runs_that_stop_stop_where_they_stop_run_by_run():
    """Runs stopped by each bound at different samples, beside runs that complete: the same
    status, sample, joint, value and metrics over the kept samples."""
    n_runs = 10
    q0 = np.zeros((n_runs, 2))
    q0[1] = [2.6, 0.0]  # beyond q_max from the start
    dq0 = np.zeros((n_runs, 2))
    dq0[6] = [0.0, 40.0]  # over dq_max after the first sample
    q0[8] = [-1.0, 1.0]  # far from the reference: a torque over tau_max
    lanes, runs = _both(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                        duration=0.3, q0=q0, dq0=dq0,
                        bounds={"q_max": 2.5, "dq_max": 30.0, "tau_max": TAU_MAX})
    assert set(runs.status) == {"ok", "diverged"}
    assert len(set(runs.n_samples.tolist())) >= 3
    _assert_same(lanes, runs)


def test_the_thread_count_does_not_change_the_lanes_numbers():
    arms, dists = _runs(24)
    kw = dict(duration=0.2, disturbance=dists, noise=tc.MeasurementNoise(3e-3),
              seed=list(range(24)), lanes="exact")
    first = simulate_batch(arms, paper.controller("antsm"), paper.trajectory(1), threads=1, **kw)
    other = simulate_batch(arms, paper.controller("antsm"), paper.trajectory(1),
                           threads=numba.config.NUMBA_NUM_THREADS, **kw)
    _assert_same(first, other)


def test_fast_is_the_old_name_of_the_exact_lanes():
    """Since every path takes its trigonometry from ``tdcontrol._trig``, ``lanes="fast"`` has
    nothing left to trade: it warns and runs the exact lanes, the serial numbers bit for bit."""
    with pytest.warns(DeprecationWarning, match=r"lanes='fast'\) is deprecated"):
        fast = paper.monte_carlo(1, "antsm", 16, duration=0.6, lanes="fast")
    runs = paper.monte_carlo(1, "antsm", 16, duration=0.6, lanes=False)
    assert fast.settings["lanes"] == "exact"
    _assert_same(fast, runs)


def test_a_disturbance_phase_beyond_the_reduction_range_gives_the_serial_bits():
    """A sine of 20 kHz passes ``_trig.MAX_ARG`` (1e5 rad) at t = 0.8 s: from then on each lane
    takes the C library's sine for that argument, as the serial loop does."""
    arms = [paper.arm(m2=1.0 + 0.01 * i) for i in range(8)]
    kw = dict(duration=1.0, disturbance=tc.SineDisturbance(0.5, 2.0e4))
    lanes = simulate_batch(arms, paper.controller("antsm"), paper.trajectory(1),
                           lanes="exact", **kw)
    runs = simulate_batch(arms, paper.controller("antsm"), paper.trajectory(1), lanes=False,
                          **kw)
    assert 2.0 * math.pi * 2.0e4 * kw["duration"] > _trig.MAX_ARG
    _assert_same(lanes, runs)


def test_lanes_refuse_what_they_cannot_run_by_name():
    traj = paper.trajectory(1)
    with pytest.raises(ParameterError, match=r"simulate_batch.lanes='exact': the lanes keep "
                                             r"metrics only \(series= needs the per-run path\)"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1,
                       series=("tau",), lanes=True)
    with pytest.raises(ParameterError, match=r"lanes='exact': the lanes run the TDC family"):
        simulate_batch(paper.arm(), paper.controller("computed-torque"), traj, duration=0.1,
                       lanes="exact")
    with pytest.raises(ParameterError, match=r"lanes='exact': the lanes take no measurement"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1,
                       measurement_delay=2, lanes="exact")
    with pytest.raises(ParameterError, match=r"at most one sine term"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1,
                       disturbance=tc.SineDisturbance(1.0, 0.5) + tc.SineDisturbance(0.2, 2.0),
                       lanes="exact")
    with pytest.raises(ParameterError, match=r"simulate_batch.lanes must be None, True, False, "
                                             r"'exact' or 'fast', got 'vector'"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1,
                       lanes="vector")


def test_automatic_mode_uses_lanes_only_where_they_apply():
    traj = paper.trajectory(1)
    kw = dict(duration=0.05)
    full = _lanes.LANES
    assert simulate_batch([paper.arm()] * full, paper.controller("antsm"), traj,
                          **kw).settings["lanes"] == "exact"
    assert simulate_batch([paper.arm()] * (full - 1), paper.controller("antsm"), traj,
                          **kw).settings["lanes"] is None  # fewer runs than lanes
    assert simulate_batch([paper.arm()] * full, paper.controller("antsm"), traj, series="tau",
                          **kw).settings["lanes"] is None


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"),
                    reason="the packed-instruction names checked are x86's")
def test_the_lane_loops_compile_to_packed_instructions():
    """The dynamics of one RK4 stage for a block (the hot loop): packed multiplies and adds
    (``vmulpd``/``mulpd`` on xmm, ymm or zmm registers), with the packed sine and cosine too."""
    S = np.random.default_rng(0).uniform(0.5, 1.5, _lanes._N_ROWS * _lanes.LANES)
    # The kernel's own function (one copy for the four stages), compiled afresh: the cached
    # one cannot be inspected.
    accel = numba.njit(cache=False)(_lanes._accel.py_func)
    accel(S, _lanes.LANES, 0.1)
    asm = accel.inspect_asm(accel.signatures[0])
    packed = re.findall(r"\b(v?(?:mul|add|sub|div)pd)\b", asm)
    assert len(packed) >= 50, packed[:10]
