"""Tests of tdcontrol.trajectories: closed forms, continuity, derivatives, shapes, validation."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tdcontrol.errors import ParameterError, ParameterTypeError, ShapeError
from tdcontrol.trajectories import (
    PiecewiseLinear,
    QuinticViaPoints,
    SampledTrajectory,
    Sinusoid,
    Trajectory,
    sample_grid,
)

TIMES = [0.0, 2.0, 6.0, 7.5]
POINTS = [[0.0, 1.0], [0.5, -0.2], [-0.3, 0.3], [0.1, 0.3]]


def quintic() -> QuinticViaPoints:
    return QuinticViaPoints(TIMES, POINTS)


def all_kinds(n: int = 2) -> list[Trajectory]:
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 4.0, 41)
    return [
        QuinticViaPoints(TIMES, rng.normal(size=(len(TIMES), n))),
        PiecewiseLinear(TIMES, rng.normal(size=(len(TIMES), n))),
        Sinusoid(rng.uniform(0.1, 1.0, n), 0.3, phase=0.2, n=n),
        SampledTrajectory(t, np.sin(t)[:, None] * rng.normal(size=n)),
    ]


def central_diff(f, t: np.ndarray, h: float) -> np.ndarray:
    return (f(t + h) - f(t - h)) / (2.0 * h)


# --- QuinticViaPoints ------------------------------------------------------------------------

def test_quintic_passes_through_via_points_at_rest():
    q, dq, ddq = quintic().sample(np.array(TIMES))
    np.testing.assert_allclose(q, POINTS, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dq, 0.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ddq, 0.0, rtol=0, atol=1e-15)


def test_quintic_midpoint_is_halfway():
    mids = 0.5 * (np.array(TIMES[1:]) + np.array(TIMES[:-1]))
    q, _, ddq = quintic().sample(mids)
    p = np.array(POINTS)
    np.testing.assert_allclose(q, 0.5 * (p[1:] + p[:-1]), rtol=0, atol=1e-15)
    # The blend is odd about the midpoint, so the acceleration crosses zero there.
    np.testing.assert_allclose(ddq, 0.0, rtol=0, atol=1e-14)


@pytest.mark.parametrize("boundary", TIMES[1:-1])
def test_quintic_is_continuous_across_segment_boundaries(boundary):
    traj = quintic()
    eps = 1e-7
    left = traj.sample(boundary - eps)
    right = traj.sample(boundary + eps)
    at = traj.sample(boundary)
    for lo, hi, mid in zip(left, right, at, strict=True):
        np.testing.assert_allclose(lo, mid, rtol=0, atol=1e-5)
        np.testing.assert_allclose(hi, mid, rtol=0, atol=1e-5)
    # Both sides approach rest: the jump is zero, not merely small.
    np.testing.assert_allclose(left[2], 0.0, atol=1e-5)
    np.testing.assert_allclose(right[2], 0.0, atol=1e-5)


def test_quintic_derivatives_match_central_differences():
    traj = quintic()
    t = np.linspace(-0.5, 8.0, 853)
    h = 1e-5
    _, dq, ddq = traj.sample(t)
    np.testing.assert_allclose(central_diff(lambda x: traj.sample(x)[0], t, h), dq,
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(central_diff(lambda x: traj.sample(x)[1], t, h), ddq,
                               rtol=0, atol=1e-7)


def test_quintic_peak_velocity_is_15_8_of_mean_velocity():
    traj = QuinticViaPoints([1.0, 3.5], [0.2, 1.4])
    mean_velocity = (1.4 - 0.2) / 2.5
    _, dq_mid, _ = traj.sample(2.25)
    assert dq_mid[0] == pytest.approx(15.0 / 8.0 * mean_velocity, rel=1e-13)
    _, dq, _ = traj.sample(np.linspace(1.0, 3.5, 100001))
    assert dq.max() == pytest.approx(15.0 / 8.0 * mean_velocity, rel=1e-8)
    assert dq.max() <= 15.0 / 8.0 * mean_velocity * (1 + 1e-14)
    assert dq.min() >= 0.0


def test_quintic_closed_form_at_quarter_phase():
    traj = QuinticViaPoints([0.0, 4.0], [1.0, 3.0])
    s, D, T = 0.25, 2.0, 4.0
    q, dq, ddq = traj.sample(1.0)
    assert q[0] == pytest.approx(1.0 + D * (10 * s**3 - 15 * s**4 + 6 * s**5), rel=1e-14)
    assert dq[0] == pytest.approx(D / T * (30 * s**2 - 60 * s**3 + 30 * s**4), rel=1e-14)
    assert ddq[0] == pytest.approx(D / T**2 * (60 * s - 180 * s**2 + 120 * s**3), rel=1e-14)


def test_quintic_holds_before_start_and_after_end():
    traj = QuinticViaPoints([1.0, 2.0, 4.0], [[0.1, 0.2], [0.5, 0.6], [-0.4, 0.9]])
    q, dq, ddq = traj.sample(np.array([-3.0, 0.0, 0.999, 4.0, 4.001, 1e6]))
    np.testing.assert_array_equal(q[:3], [[0.1, 0.2]] * 3)
    np.testing.assert_allclose(q[3:], [[-0.4, 0.9]] * 3, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(dq[[0, 1, 2, 4, 5]], 0.0)
    np.testing.assert_array_equal(ddq[[0, 1, 2, 4, 5]], 0.0)


def test_quintic_one_dimensional_points_mean_one_joint():
    traj = QuinticViaPoints([0.0, 1.0, 3.0], [0.0, 1.0, -1.0])
    assert traj.n == 1
    q, dq, ddq = traj.sample([0.0, 1.0, 3.0])
    assert q.shape == dq.shape == ddq.shape == (3, 1)
    np.testing.assert_allclose(q[:, 0], [0.0, 1.0, -1.0], atol=1e-15)


def test_quintic_duration_and_covers():
    traj = quintic()
    assert traj.duration == 7.5
    assert traj.covers(7.5)
    assert traj.covers(0.0)
    assert traj.covers(7.5 * (1 + 1e-12))  # rounding of N * dt
    assert not traj.covers(7.51)


@given(
    steps=st.lists(st.floats(0.05, 5.0), min_size=1, max_size=5),
    values=st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6),
)
@settings(max_examples=60, deadline=None)
def test_quintic_segments_are_monotone_between_their_via_points(steps, values):
    times = np.concatenate([[0.0], np.cumsum(steps)])
    points = np.array(values[: times.size])
    traj = QuinticViaPoints(times, points)
    t = np.linspace(times[0], times[-1], 2001)
    q, dq, _ = traj.sample(t)
    idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
    lo = np.minimum(points[idx], points[idx + 1])
    hi = np.maximum(points[idx], points[idx + 1])
    assert np.all(q[:, 0] >= lo - 1e-12)
    assert np.all(q[:, 0] <= hi + 1e-12)
    # Velocity never points against the segment's direction.
    assert np.all(dq[:, 0] * np.sign(points[idx + 1] - points[idx]) >= -1e-12)


# --- PiecewiseLinear -------------------------------------------------------------------------

def test_piecewise_linear_triangle_values_and_slopes():
    deg = np.pi / 180.0
    traj = PiecewiseLinear([0.0, 2.0, 6.0], np.array([0.0, 30.0, -30.0]) * deg)
    t = np.array([-1.0, 0.0, 1.0, 2.0, 4.0, 5.0, 6.0, 8.0])
    q, dq, ddq = traj.sample(t)
    np.testing.assert_allclose(q[:, 0] / deg, [0, 0, 15, 30, 0, -15, -30, -30], atol=1e-12)
    # Right-sided velocity at a corner, zero before the start and from the end on.
    np.testing.assert_allclose(dq[:, 0] / deg, [0, 15, 15, -15, -15, -15, 0, 0], atol=1e-12)
    np.testing.assert_array_equal(ddq, 0.0)


def test_piecewise_linear_velocity_is_the_derivative_away_from_corners():
    traj = PiecewiseLinear(TIMES, POINTS)
    t = np.array([0.5, 1.7, 3.0, 5.9, 7.0])
    _, dq, _ = traj.sample(t)
    np.testing.assert_allclose(central_diff(lambda x: traj.sample(x)[0], t, 1e-6), dq,
                               rtol=0, atol=1e-8)


def test_piecewise_linear_to_dict():
    traj = PiecewiseLinear([0, 1], [[0, 1], [2, 3]])
    assert traj.to_dict() == {"kind": "PiecewiseLinear", "times": [0.0, 1.0],
                              "points": [[0.0, 1.0], [2.0, 3.0]]}
    assert traj.duration == 1.0


# --- Sinusoid --------------------------------------------------------------------------------

def test_sinusoid_matches_closed_form():
    A = np.array([0.5, 1.0, 0.0])
    f = np.array([0.2, 1.5, 3.0])
    phi = np.array([0.0, 0.3, -1.0])
    c = np.array([0.1, -0.2, 0.4])
    traj = Sinusoid(A, f, phi, c)
    t = np.linspace(-1.0, 10.0, 257)
    q, dq, ddq = traj.sample(t)
    w = 2 * np.pi * f
    arg = np.outer(t, w) + phi
    np.testing.assert_allclose(q, c + A * np.sin(arg), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(dq, A * w * np.cos(arg), rtol=1e-14, atol=1e-13)
    np.testing.assert_allclose(ddq, -A * w**2 * np.sin(arg), rtol=1e-14, atol=1e-12)


def test_sinusoid_derivatives_match_central_differences():
    traj = Sinusoid([0.5, 1.2], [0.4, 0.9], phase=[0.1, 2.0])
    t = np.linspace(0.0, 5.0, 101)
    _, dq, ddq = traj.sample(t)
    h = 1e-5
    np.testing.assert_allclose(central_diff(lambda x: traj.sample(x)[0], t, h), dq,
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(central_diff(lambda x: traj.sample(x)[1], t, h), ddq,
                               rtol=0, atol=1e-7)


def test_sinusoid_joint_count():
    assert Sinusoid(1.0, 0.5).n == 1
    assert Sinusoid(1.0, 0.5, n=4).n == 4
    assert Sinusoid(1.0, [0.5, 0.2, 0.1]).n == 3  # from the first vector argument
    assert Sinusoid(1.0, 0.5, offset=np.zeros(5)).n == 5
    q, _, _ = Sinusoid(1.0, 0.25, n=4).sample(1.0)
    np.testing.assert_allclose(q, np.ones(4), atol=1e-15)


def test_sinusoid_zero_frequency_is_constant():
    q, dq, ddq = Sinusoid(2.0, 0.0, phase=np.pi / 2, offset=1.0).sample([0.0, 3.0])
    np.testing.assert_allclose(q, 3.0, atol=1e-15)
    np.testing.assert_array_equal(dq, 0.0)
    np.testing.assert_array_equal(ddq, 0.0)


def test_sinusoid_is_defined_for_all_time():
    traj = Sinusoid(1.0, 1.0)
    assert traj.duration == math.inf
    assert traj.covers(1e9)


@given(A=st.floats(0.0, 10.0), f=st.floats(0.0, 50.0), phase=st.floats(-10.0, 10.0),
       offset=st.floats(-5.0, 5.0), t=st.floats(-100.0, 100.0))
@settings(max_examples=100, deadline=None)
def test_sinusoid_stays_within_its_amplitude(A, f, phase, offset, t):
    q, _, _ = Sinusoid(A, f, phase, offset).sample(t)
    assert abs(q[0] - offset) <= A * (1 + 1e-12) + 1e-12


# --- SampledTrajectory -----------------------------------------------------------------------

def poly(t):
    """q = 1 + 2 t - 0.5 t^2 and its derivatives: np.gradient's second-order edges are exact."""
    return 1.0 + 2.0 * t - 0.5 * t**2, 2.0 - t, -np.ones_like(t)


def test_sampled_reproduces_a_quadratic_on_a_nonuniform_grid():
    grid = np.array([0.0, 0.1, 0.3, 0.4, 0.8, 1.0, 1.5, 2.0])
    q, dq, ddq = poly(grid)
    traj = SampledTrajectory(grid, q)
    np.testing.assert_allclose(traj.dq[:, 0], dq, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.ddq[:, 0], ddq, rtol=0, atol=1e-10)
    out = traj.sample(grid)
    for got, want in zip(out, (q, dq, ddq), strict=True):
        np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=1e-10)
    # Linear interpolation is exact for the (linear) velocity, and within h^2/8 |q''| for q.
    t = np.array([0.05, 0.2, 0.65, 1.25, 1.9])
    q_t, dq_t, ddq_t = traj.sample(t)
    want_q, want_dq, want_ddq = poly(t)
    np.testing.assert_allclose(dq_t[:, 0], want_dq, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ddq_t[:, 0], want_ddq, rtol=0, atol=1e-10)
    assert np.all(np.abs(q_t[:, 0] - want_q) <= 0.5**2 / 8 * 1.0 + 1e-12)
    # q'' < 0: the chord lies below the parabola.
    assert np.all(q_t[:, 0] <= want_q + 1e-15)


def test_sampled_interpolates_linearly_between_samples():
    traj = SampledTrajectory([0.0, 1.0, 3.0], [[0.0, 10.0], [2.0, 20.0], [-2.0, 0.0]],
                             dq=np.zeros((3, 2)), ddq=np.ones((3, 2)))
    q, dq, ddq = traj.sample(np.array([0.5, 2.0]))
    np.testing.assert_allclose(q, [[1.0, 15.0], [0.0, 10.0]])
    np.testing.assert_array_equal(dq, 0.0)  # as given, not derived
    np.testing.assert_array_equal(ddq, 1.0)


def test_sampled_holds_outside_its_samples():
    grid = np.linspace(0.5, 2.0, 7)
    q, _, _ = poly(grid)
    traj = SampledTrajectory(grid, q)
    out_q, out_dq, out_ddq = traj.sample(np.array([0.0, 0.4, 2.0, 2.5]))
    np.testing.assert_allclose(out_q[:, 0], [q[0], q[0], q[-1], q[-1]])
    np.testing.assert_array_equal(out_dq[[0, 1, 3]], 0.0)
    np.testing.assert_array_equal(out_ddq[[0, 1, 3]], 0.0)
    assert out_dq[2, 0] == pytest.approx(2.0 - 2.0, abs=1e-12)
    assert traj.duration == 2.0
    assert traj.covers(2.0)
    assert not traj.covers(2.1)


def test_sampled_to_dict_records_only_what_was_given():
    traj = SampledTrajectory([0, 1, 2], [0, 1, 4])
    d = traj.to_dict()
    assert d == {"kind": "SampledTrajectory", "t": [0.0, 1.0, 2.0],
                 "q": [[0.0], [1.0], [4.0]], "dq": None, "ddq": None}
    given_dq = SampledTrajectory([0, 1], [0, 1], dq=[1, 1], ddq=[0, 0]).to_dict()
    assert given_dq["dq"] == [[1.0], [1.0]]
    assert given_dq["ddq"] == [[0.0], [0.0]]


def test_sampled_arrays_are_read_only_copies():
    q = np.array([0.0, 1.0, 4.0])
    traj = SampledTrajectory([0.0, 1.0, 2.0], q)
    q[0] = 99.0
    assert traj.q[0, 0] == 0.0
    with pytest.raises(ValueError):
        traj.q[0, 0] = 1.0


# --- Shapes, serialisation, common behaviour -------------------------------------------------

@pytest.mark.parametrize("n", [1, 2, 7])
def test_scalar_and_array_time_shapes(n):
    for traj in all_kinds(n):
        assert traj.n == n
        scalar = traj.sample(1.3)
        array = traj.sample(np.array([0.0, 1.3, 2.0]))
        single = traj.sample([1.3])
        empty = traj.sample(np.array([]))
        for s, a, one, e in zip(scalar, array, single, empty, strict=True):
            assert s.shape == (n,)
            assert a.shape == (3, n)
            assert one.shape == (1, n)
            assert e.shape == (0, n)
            np.testing.assert_array_equal(s, a[1])
            np.testing.assert_array_equal(one[0], s)


def test_numpy_scalar_times_are_scalars():
    for t in (np.float64(1.0), np.array(1.0), np.int64(1), 1):
        q, _, _ = quintic().sample(t)
        assert q.shape == (2,)


def test_sampling_order_does_not_matter():
    for traj in all_kinds(3):
        t = np.array([3.0, 0.2, 1.7, -0.5, 2.9])
        order = np.argsort(t)
        for a, b in zip(traj.sample(t), traj.sample(t[order]), strict=True):
            np.testing.assert_array_equal(a[order], b)


@pytest.mark.parametrize("traj", all_kinds(3), ids=lambda tr: type(tr).__name__)
def test_to_dict_is_json_and_round_trips(traj):
    d = json.loads(json.dumps(traj.to_dict(), allow_nan=False))
    assert d["kind"] == type(traj).__name__
    rebuilt = Trajectory.from_dict(d)
    assert type(rebuilt) is type(traj)
    t = np.linspace(-1.0, 9.0, 97)
    for a, b in zip(traj.sample(t), rebuilt.sample(t), strict=True):
        np.testing.assert_array_equal(a, b)


def test_trajectory_is_abstract():
    with pytest.raises(TypeError):
        Trajectory()


def test_custom_subclass_gets_sample_and_covers():
    class Ramp(Trajectory):
        n = 1

        @property
        def duration(self):
            return 5.0

        def _sample(self, t):
            return t[:, None], np.ones((t.size, 1)), np.zeros((t.size, 1))

        def to_dict(self):
            return {"kind": "Ramp"}

    q, dq, _ = Ramp().sample(2.0)
    assert q.tolist() == [2.0] and dq.tolist() == [1.0]
    assert Ramp().covers(5.0) and not Ramp().covers(6.0)
    with pytest.raises(ParameterError, match=re.escape("Ramp.sample.t must be finite, got nan")):
        Ramp().sample(float("nan"))


def test_repr_mentions_the_essentials():
    assert repr(quintic()) == "QuinticViaPoints(n=2, times=[0, 2, 6, 7.5])"
    assert "amplitude=[1, 2]" in repr(Sinusoid([1, 2], 0.5))
    assert repr(SampledTrajectory([0, 1, 2], [0, 1, 4])) == (
        "SampledTrajectory(n=1, 3 samples from 0 s to 2 s)")


# --- Validation ------------------------------------------------------------------------------

@pytest.mark.parametrize(
    ("make", "exc", "msg"),
    [
        (lambda: QuinticViaPoints([0, 3, 3, 7], [0, 1, 2, 3]), ParameterError,
         "QuinticViaPoints.times must be strictly increasing, got [0, 3, 3, 7]"),
        (lambda: PiecewiseLinear([0, 2, 1], [0, 1, 2]), ParameterError,
         "PiecewiseLinear.times must be strictly increasing, got [0, 2, 1]"),
        (lambda: QuinticViaPoints([0], [[1.0, 2.0]]), ParameterError,
         "QuinticViaPoints.times must have at least 2 entries, got [0]"),
        (lambda: QuinticViaPoints([0, 1, float("nan")], [0, 1, 2]), ParameterError,
         "QuinticViaPoints.times must contain only finite numbers, got [0, 1, nan]"),
        (lambda: QuinticViaPoints([[0, 1], [2, 3]], [0, 1]), ShapeError,
         "QuinticViaPoints.times: expected shape (N,), got shape (2, 2)"),
        (lambda: QuinticViaPoints([0, 1, 2], np.zeros((4, 2))), ShapeError,
         "QuinticViaPoints.points: expected shape (3, N), got shape (4, 2)"),
        (lambda: QuinticViaPoints([0, 1, 2], [0, 1]), ShapeError,
         "QuinticViaPoints.points: expected shape (3,), got shape (2,)"),
        (lambda: QuinticViaPoints([0, 1], np.zeros((2, 0))), ShapeError,
         "QuinticViaPoints.points: expected shape (2, n) with n >= 1, got shape (2, 0)"),
        (lambda: QuinticViaPoints([0, 1], [0.0, math.inf]), ParameterError,
         "QuinticViaPoints.points must contain only finite numbers, got [0, inf]"),
        (lambda: PiecewiseLinear([0, 1], "ab"), ParameterTypeError,
         "PiecewiseLinear.points must be an array of real numbers, got 'ab'"),
        (lambda: PiecewiseLinear(None, [0, 1]), ParameterTypeError,
         "PiecewiseLinear.times must be an array of real numbers, got None"),
        (lambda: Sinusoid(-1, 0.5), ParameterError,
         "Sinusoid.amplitude must be >= 0, got -1"),
        (lambda: Sinusoid(1.0, [0.5, -0.1]), ParameterError,
         "Sinusoid.frequency must be >= 0, got [0.5, -0.1]"),
        (lambda: Sinusoid(1.0, float("nan")), ParameterError,
         "Sinusoid.frequency must be >= 0, got nan"),
        (lambda: Sinusoid(1.0, 0.5, phase=math.inf), ParameterError,
         "Sinusoid.phase must be finite, got inf"),
        (lambda: Sinusoid([1, 2], [1, 2, 3]), ShapeError,
         "Sinusoid.frequency: expected a scalar or shape (2,), got shape (3,)"),
        (lambda: Sinusoid([1, 2], 1.0, n=3), ShapeError,
         "Sinusoid.amplitude: expected a scalar or shape (3,), got shape (2,)"),
        (lambda: Sinusoid([], 1.0), ShapeError,
         "Sinusoid.amplitude: expected a scalar or a non-empty vector, got shape (0,)"),
        (lambda: Sinusoid(1.0, 1.0, n="2"), ParameterTypeError,
         "Sinusoid.n must be an integer, got '2'"),
        (lambda: Sinusoid(1.0, 1.0, n=0), ParameterError,
         "Sinusoid.n must be an integer in [1, 1000], got 0"),
        (lambda: Sinusoid("big", 1.0), ParameterTypeError,
         "Sinusoid.amplitude must be a real number or a vector of real numbers, got 'big'"),
        (lambda: SampledTrajectory([0, 1], [0, 1]), ParameterError,
         "SampledTrajectory.t must have at least 3 entries (to derive dq and ddq with "
         "np.gradient), got [0, 1]"),
        (lambda: SampledTrajectory([0], [0], dq=[0], ddq=[0]), ParameterError,
         "SampledTrajectory.t must have at least 2 entries, got [0]"),
        (lambda: SampledTrajectory([0, 2, 1], [0, 1, 2]), ParameterError,
         "SampledTrajectory.t must be strictly increasing, got [0, 2, 1]"),
        (lambda: SampledTrajectory([0, 1, 2], np.zeros((3, 2)), dq=np.zeros(3)), ShapeError,
         "SampledTrajectory.dq: expected shape (3, 2) like q, got shape (3,)"),
        (lambda: SampledTrajectory([0, 1, 2], np.zeros(3), ddq=np.zeros(2)), ShapeError,
         "SampledTrajectory.ddq: expected shape (3,), got shape (2,)"),
        (lambda: SampledTrajectory([0, 1, 2], [0, float("nan"), 1]), ParameterError,
         "SampledTrajectory.q must contain only finite numbers, got [0, nan, 1]"),
    ],
)
def test_constructor_validation_messages(make, exc, msg):
    with pytest.raises(exc, match=re.escape(msg)) as info:
        make()
    assert str(info.value) == msg
    assert info.value.owner == msg.split(".")[0]


@pytest.mark.parametrize(
    ("t", "exc", "msg"),
    [
        (float("nan"), ParameterError, "QuinticViaPoints.sample.t must be finite, got nan"),
        ([0.0, math.inf], ParameterError,
         "QuinticViaPoints.sample.t must contain only finite numbers, got [0, inf]"),
        (np.zeros((2, 2)), ShapeError,
         "QuinticViaPoints.sample.t: expected shape (N,), got shape (2, 2)"),
        ("1.0", ParameterTypeError, "QuinticViaPoints.sample.t must be a real number, got '1.0'"),
        (None, ParameterTypeError, "QuinticViaPoints.sample.t must be a real number, got None"),
    ],
)
def test_sample_validation_messages(t, exc, msg):
    with pytest.raises(exc, match=re.escape(msg)):
        quintic().sample(t)


def test_covers_validation():
    msg = "QuinticViaPoints.covers.duration must be >= 0, got -1"
    with pytest.raises(ParameterError, match=re.escape(msg)):
        quintic().covers(-1)
    with pytest.raises(ParameterTypeError):
        quintic().covers("10")


def test_from_dict_validation():
    with pytest.raises(ParameterTypeError, match=re.escape(
            "Trajectory.from_dict.data must be a mapping with a 'kind' key, got [1, 2]")):
        Trajectory.from_dict([1, 2])
    with pytest.raises(ParameterError, match=re.escape(
            "Trajectory.from_dict.kind must be one of 'QuinticViaPoints', 'PiecewiseLinear', "
            "'Sinusoid', 'SampledTrajectory', got 'Sinusiod' (did you mean 'Sinusoid'?)")):
        Trajectory.from_dict({"kind": "Sinusiod", "amplitude": 1, "frequency": 1})
    with pytest.raises(ParameterError, match=re.escape(
            "Sinusoid: unknown argument 'frequecy'; valid: amplitude, frequency, n, offset, "
            "phase (did you mean 'frequency'?)")):
        Trajectory.from_dict({"kind": "Sinusoid", "amplitude": 1, "frequecy": 1})


def test_errors_are_builtin_exceptions_too():
    with pytest.raises(ValueError):
        QuinticViaPoints([0, 0], [0, 1])
    with pytest.raises(TypeError):
        QuinticViaPoints([0, 1], "xy")
    with pytest.raises(ParameterError) as info:
        QuinticViaPoints([0, 0], [0, 1])
    assert (info.value.owner, info.value.name) == ("QuinticViaPoints", "times")


def test_sample_grid_is_the_samples_memoised_by_value_and_read_only():
    """A sampled grid is a pure function of the trajectory's values and the grid: an equal
    trajectory gets the same (read-only) arrays back, a different one or grid its own, and
    the values are those of ``sample`` on the grid, bit for bit."""
    traj = QuinticViaPoints([0.0, 1.0, 2.0], [[0.0, 0.1], [0.5, -0.2], [0.0, 0.3]])
    grid = sample_grid(traj, 2000, 1e-3)
    t = np.arange(2001) * 1e-3
    np.testing.assert_array_equal(grid.t, t)
    for got, want in zip(grid[1:4], traj.sample(t), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(grid.ref, np.stack(traj.sample(t), axis=1))
    for arr in grid:
        assert not arr.flags.writeable
        assert arr.flags.c_contiguous
    with pytest.raises(ValueError):
        grid.q_d[0, 0] = 1.0
    twin = QuinticViaPoints([0.0, 1.0, 2.0], [[0.0, 0.1], [0.5, -0.2], [0.0, 0.3]])
    assert sample_grid(twin, 2000, 1e-3).ref is grid.ref
    moved = QuinticViaPoints([0.0, 1.0, 2.0], [[0.0, 0.1], [0.5, -0.2], [0.0, 0.4]])
    assert sample_grid(moved, 2000, 1e-3).ref is not grid.ref
    assert sample_grid(moved, 2000, 1e-3).q_d[-1, 1] == pytest.approx(0.4, abs=1e-15)
    assert sample_grid(traj, 1000, 2e-3).ref is not grid.ref
    # Another kind with the same arrays is another trajectory.
    lines = PiecewiseLinear([0.0, 1.0, 2.0], [[0.0, 0.1], [0.5, -0.2], [0.0, 0.3]])
    np.testing.assert_array_equal(sample_grid(lines, 2000, 1e-3).q_d, lines.sample(t)[0])


def test_sample_grid_does_not_memoise_subclasses():
    """A subclass may sample differently from the same arrays: it is sampled every time."""

    class Doubled(QuinticViaPoints):
        def _sample(self, t):
            q, dq, ddq = super()._sample(t)
            return 2.0 * q, 2.0 * dq, 2.0 * ddq

    base = QuinticViaPoints([0.0, 1.0], [[0.0], [1.0]])
    doubled = Doubled([0.0, 1.0], [[0.0], [1.0]])
    a, b = sample_grid(base, 100, 0.01), sample_grid(doubled, 100, 0.01)
    np.testing.assert_array_equal(b.q_d, 2.0 * a.q_d)
    assert sample_grid(doubled, 100, 0.01).ref is not b.ref
