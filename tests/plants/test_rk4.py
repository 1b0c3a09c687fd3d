"""The one RK4 stage sequence (``plants/rk4.py``): written once, the same bits for every kind of
vector (arrays compiled and in numpy, scalar pairs), fourth order, and its stop rules."""

import math
import pathlib
import re

import numpy as np
import pytest
from numba import njit

from tdcontrol.plants import rk4

_SRC = pathlib.Path(rk4.__file__).resolve().parents[1]


def test_the_stage_sequence_is_written_once():
    """Only rk4.py forms the step's weight h / 6: every integrator of the package (plants, the
    fused loop, the lanes) goes through rk4_steps."""
    pattern = re.compile(r"h\s*/\s*6(\.0)?\b")
    found = sorted(str(p.relative_to(_SRC)) for p in _SRC.rglob("*.py")
                   if pattern.search(p.read_text()))
    assert found == ["plants/rk4.py"]


# A pendulum with viscous damping and a time-varying torque, ddq = -sin q - 0.1 dq + d(t),
# d(t) = 0.3 cos(2 t) set at each stage: exercises the stage times and the disturbance hook.
@njit(inline="always")
def _pair_disturbance(ctx, t, sub, j):
    d = 0.3 * math.cos(2.0 * t)
    return d, -d


@njit(inline="always")
def _pair_accel(ctx, t, x, v, d, out):
    return True, (-math.sin(x[0]) - 0.1 * v[0] + d[0], -math.sin(x[1]) - 0.1 * v[1] + d[1])


@njit(inline="always")
def _array_disturbance(ctx, t, sub, j):
    d = ctx
    d[0] = 0.3 * math.cos(2.0 * t)
    d[1] = -d[0]
    return d


@njit(inline="always")
def _array_accel(ctx, t, q, dq, d, out):
    for i in range(2):
        out[i] = -math.sin(q[i]) - 0.1 * dq[i] + d[i]
    return True, out


@njit
def _pairs(t, h, substeps, x, v):
    d = _pair_disturbance(0, t, 0, 0)
    a0 = _pair_accel(0, t, x, v, d, 0)[1]
    return rk4.rk4_steps(rk4.pair_point, rk4.pair_combine, _pair_accel, _pair_disturbance,
                         rk4.pair_carry_on, 0, t, h, substeps, x, v, a0, rk4.PAIR_BUF)


@njit
def _arrays(t, h, substeps, q, dq):
    d = np.empty(2)
    a0 = _array_accel(d, t, q, dq, _array_disturbance(d, t, 0, 0), np.empty(2))[1]
    scratch = (np.empty(2), np.empty(2), np.empty(2), np.empty(2), np.empty(2), np.empty(2),
               np.empty(2), np.empty(2))
    ok = rk4.rk4_sample(_array_accel, _array_disturbance, d, t, h, substeps, q, dq, a0, scratch)
    return ok, q, dq


def _numpy(t, h, substeps, q, dq):
    d = np.empty(2)

    def disturbance(ctx, ts, sub, j):
        return _array_disturbance.py_func(d, ts, sub, j)

    def accel(ctx, ts, x, v, dd, out):
        out[:] = -np.sin(x) - 0.1 * v + dd
        return True, out

    a0 = accel(None, t, q, dq, disturbance(None, t, 0, 0), np.empty(2))[1].copy()
    ok = rk4.rk4_sample_python(accel, disturbance, None, t, h, substeps, q, dq, a0,
                               tuple(np.empty(2) for _ in range(8)))
    return ok, q, dq


@pytest.mark.parametrize("substeps", [1, 3])
def test_pairs_arrays_and_numpy_give_the_same_bits(substeps):
    q0, dq0 = np.array([0.7, -1.2]), np.array([0.4, 2.0])
    ok_p, x, v = _pairs(0.25, 1e-2, substeps, (q0[0], q0[1]), (dq0[0], dq0[1]))
    ok_a, q_a, dq_a = _arrays(0.25, 1e-2, substeps, q0.copy(), dq0.copy())
    ok_n, q_n, dq_n = _numpy(0.25, 1e-2, substeps, q0.copy(), dq0.copy())
    assert ok_p and ok_a and ok_n
    assert np.array_equal(np.array(x), q_a) and np.array_equal(np.array(v), dq_a)
    assert np.array_equal(q_n, q_a) and np.array_equal(dq_n, dq_a)
    assert not np.array_equal(q_a, q0)  # it moved


def test_fourth_order():
    """Halving the step divides the error at t = 1 s by about 2^4 = 16 (reference: 4096
    steps)."""
    x0, v0 = (0.7, -1.2), (0.4, 2.0)

    def final(steps):
        return np.array(_pairs(0.0, 1.0 / steps, steps, x0, v0)[1])

    exact = final(4096)
    errors = [np.abs(final(s) - exact).max() for s in (16, 32, 64)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(14.0 < r < 18.0 for r in ratios), ratios


@njit(inline="always")
def _failing_accel(ctx, t, x, v, d, out):
    return t < 0.015, (0.0, 0.0)  # the solve fails from t = 15 ms on


@njit
def _pairs_failing(substeps):
    return rk4.rk4_steps(rk4.pair_point, rk4.pair_combine, _failing_accel, _pair_disturbance,
                         rk4.pair_carry_on, 0, 0.0, 0.01, substeps, (0.0, 0.0), (1.0, 1.0),
                         (0.0, 0.0), rk4.PAIR_BUF)


def test_pairs_stop_at_the_first_failed_substep():
    """The second substep's stages (t >= 15 ms) fail: the state is that after it, and no third
    substep runs (the position would be 0.03 after three)."""
    ok, x, v = _pairs_failing(5)
    assert not ok
    assert x[0] == pytest.approx(0.02, rel=1e-12)
