"""Property tests of the scalar kernels every control law is built from."""

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from tdcontrol.controllers import kernels as K

# Compiled (or loaded from numba's cache) before hypothesis times the first example.
K.sat(0.0), K.sig(1.0, 0.5), K.sgn(0.0)

reals = st.floats(-1e6, 1e6, allow_nan=False)
exponents = st.floats(0.05, 2.0)


@given(reals)
def test_sat_is_bounded_by_one_and_identity_inside(x):
    y = K.sat(x)
    assert -1.0 <= y <= 1.0
    if abs(x) <= 1.0:
        assert y == x


@given(reals, exponents)
def test_sig_is_odd(x, p):
    assert K.sig(-x, p) == -K.sig(x, p)


@given(reals, reals, exponents)
def test_sig_is_monotone(x, y, p):
    assume(x < y)
    assert K.sig(x, p) <= K.sig(y, p)


@given(reals, exponents)
def test_sig_magnitude_and_sign(x, p):
    assume(x == 0.0 or abs(x) > 1e-100)  # |x|^p underflows to 0 below that
    y = K.sig(x, p)
    assert np.sign(y) == np.sign(x)
    assert np.isclose(abs(y), abs(x) ** p, rtol=1e-12)


def test_sgn_of_zero_is_zero():
    assert (K.sgn(0.0), K.sgn(2.0), K.sgn(-3.0)) == (0.0, 1.0, -1.0)
    assert K.sig(0.0, 0.5) == 0.0
