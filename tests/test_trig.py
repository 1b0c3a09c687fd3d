"""The simulator's sine and cosine (``tdcontrol/_trig.py``): within one unit in the last place of
the C library's, NaN for non-finite arguments, the C library's beyond ``MAX_ARG``, the arm's
``cos(q1 + q2)`` by the addition theorem within a few units of 2^-53, and the same bits
compiled and as plain Python."""

import math

import numpy as np
import pytest
from numba import njit

from tdcontrol import _trig


@njit(cache=False)
def _sincos_all(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = _trig.sincos(x[i])


@njit(cache=False)
def _arm_all(q1, q2, out):
    for i in range(q1.shape[0]):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = _trig.arm_trig(q1[i], q2[i])


@njit(cache=False)
def _sin_all(x, out):
    for i in range(x.shape[0]):
        out[i] = _trig.sin(x[i])


@pytest.mark.parametrize("width", [1.0, 10.0, 200.0, _trig.MAX_ARG])
def test_sine_and_cosine_are_within_one_ulp_of_the_c_library(width):
    x = np.random.default_rng(3).uniform(-width, width, 200_000)
    x[:4] = [0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4]
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos_all(x, s, c)
    for mine, ref in ((s, np.sin(x)), (c, np.cos(x))):
        ulps = np.abs(mine - ref) / np.spacing(np.abs(ref))
        assert ulps.max() <= 1.0
        assert np.mean(mine == ref) > 0.9  # mostly the same bits
    bad = np.array([np.nan, np.inf, -np.inf])
    s, c = np.empty(3), np.empty(3)
    _sincos_all(bad, s, c)
    assert np.isnan(s).all() and np.isnan(c).all()


def test_beyond_the_reduction_range_the_c_library_answers():
    x = np.array([_trig.MAX_ARG * 1.0000001, -3.0e7, 1.0e300])
    out = np.empty(3)
    _sin_all(x, out)
    np.testing.assert_array_equal(out, np.sin(x))
    q1, q2 = np.array([2.0e5, 0.3, 6.0e4]), np.array([0.1, -3.0e5, 6.0e4])  # the last: q1 + q2
    arm = np.empty((3, 4))
    _arm_all(q1, q2, arm)
    np.testing.assert_array_equal(arm, np.column_stack(
        [np.cos(q1), np.cos(q2), np.sin(q2), np.cos(q1 + q2)]))


def test_the_arms_cos_q12_by_the_addition_theorem():
    rng = np.random.default_rng(5)
    q1, q2 = rng.uniform(-20.0, 20.0, 100_000), rng.uniform(-20.0, 20.0, 100_000)
    arm = np.empty((q1.shape[0], 4))
    _arm_all(q1, q2, arm)
    np.testing.assert_allclose(arm[:, 0], np.cos(q1), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(arm[:, 2], np.sin(q2), rtol=0, atol=2.3e-16)
    error = np.abs(arm[:, 3] - np.cos(q1 + q2))
    # cos(q1 + q2) itself rounds q1 + q2 first (up to 2^-48 for |q1 + q2| near 40): the
    # addition theorem is the more accurate of the two there; both well within 1e-14.
    assert error.max() < 1e-14
    assert np.median(error) < 1e-16


def test_plain_python_gives_the_compiled_bits():
    x = np.random.default_rng(7).uniform(-50.0, 50.0, 2000)
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos_all(x, s, c)
    py = np.array([_trig.sincos.py_func(float(v)) for v in x])
    np.testing.assert_array_equal(py[:, 0], s)
    np.testing.assert_array_equal(py[:, 1], c)
    arm = np.empty((1000, 4))
    _arm_all(x[:1000], x[1000:], arm)
    pairs = zip(x[:1000], x[1000:], strict=True)
    py = np.array([_trig.arm_trig.py_func(float(a), float(b)) for a, b in pairs])
    np.testing.assert_array_equal(py, arm)
