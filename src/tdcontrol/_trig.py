"""The simulator's one sine and cosine: plain arithmetic, the same bits in every path.

Every compiled path that simulates the two-link arm or a sinusoidal disturbance (the fused loop
on scalars and on arrays, ``TwoLinkArm.advance``, the model-based laws' nominal model, the SIMD
lanes of a batch, the plant effects, the C reference programs of ``benchmarks/c_reference``)
takes its sines and cosines from here, so that a batch run in lanes gives the serial run's
numbers bit for bit and packs eight runs into vector instructions (the C library's ``sin`` and
``cos`` are calls a compiler cannot pack: numba would need Intel's SVML, which the llvmlite
wheels on PyPI are built without).

:func:`sincos` works with selects and arithmetic only:

1. Reduction (Cody and Waite): ``n = rint(x 2/pi)``, ``r = x - n pi/2`` with ``pi/2`` split
   into four parts (the first two with 33 significant bits, so ``n P1`` and ``n P2`` are exact
   for ``|n| < 2^20``; the fourth keeps ``r`` accurate near a multiple of pi/2, where it is
   small), keeping the reduced argument as a head and a tail.
2. The kernels of fdlibm (Sun Microsystems' freely distributable libm, ``k_sin.c`` and
   ``k_cos.c``): degree-13 and degree-14 minimax polynomials on ``[-pi/4, pi/4]`` with a
   correction for the tail, error below one unit in the last place.
3. The quadrant ``n mod 4`` picks ``+-sin r`` or ``+-cos r``.

The results agree with glibc's correctly rounded ``sin``/``cos`` to within one unit in the last
place (the tests measure it over a million arguments), not bit for bit. Arguments beyond
:data:`MAX_ARG` (far outside a joint angle or a disturbance phase) go to the C library.

The arm's ``cos(q1 + q2)`` is formed by the addition theorem from the sines and cosines of
``q1`` and ``q2`` (:func:`arm_trig`): two reductions instead of three, an absolute error of a
few units of 2^-53, which is what the gravity term it feeds needs.

Each function here is compiled (LLVM inlines it into its callers, ``forceinline``) and runs as
plain Python through ``.py_func`` with the same bits (Python's float arithmetic is the same IEEE
double arithmetic, no contraction into fused multiply-adds), which ``TwoLinkArm``'s Python
methods use.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["MAX_ARG", "sincos", "sin", "arm_trig", "in_range", "arm_in_range"]

#: Largest ``|x|`` reduced here [rad]; larger arguments are handed to ``math.sin``/``math.cos``.
MAX_ARG = 1.0e5

_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
_PIO2_3 = 2.02226624871116645580e-21  # next 53 bits
_PIO2_3T = 8.47842766036889956997e-32  # pi/2 - P1 - P2 - P3: needed where r is near 0
_RINT = 6755399441055744.0  # 1.5 * 2^52: adding and subtracting it rounds to an integer

_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10

_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@njit(cache=True, forceinline=True)
def sincos(x):
    """``(sin x, cos x)`` for ``|x| <= MAX_ARG`` with selects and arithmetic only (no branch,
    no call), error below one unit in the last place; NaN for a non-finite ``x``."""
    n = (x * _TWO_OVER_PI + _RINT) - _RINT
    # x - n P1 is exact (n P1 has at most 53 bits and lies within a factor 2 of x); so is n P2.
    r1 = x - n * _PIO2_1
    w = n * _PIO2_2
    head = r1 - w
    tail = (((r1 - head) - w) - n * _PIO2_3) - n * _PIO2_3T
    y0 = head + tail
    y1 = (head - y0) + tail
    z = y0 * y0
    # fdlibm __kernel_sin(y0, y1, 1)
    rs = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    v = z * y0
    s = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * _S1)
    # fdlibm __kernel_cos(y0, y1): qx is |y0|/4 rounded to 22 bits (0 below 0.3, 0.28125 above
    # 0.78125), so that 1 - qx is exact.
    rc = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    ay = abs(y0)
    qmid = (ay * 0.25 + 1073741824.0) - 1073741824.0
    qx = 0.0 if ay < 0.3 else (0.28125 if ay > 0.78125 else qmid)
    c = (1.0 - qx) - ((0.5 * z - qx) - (z * rc - y0 * y1))
    # Quadrant n mod 4.
    m = n - 4.0 * math.floor(n * 0.25)
    sin_x = s if m == 0.0 else (c if m == 1.0 else (-s if m == 2.0 else -c))
    cos_x = c if m == 0.0 else (-s if m == 1.0 else (-c if m == 2.0 else s))
    return sin_x, cos_x


@njit(cache=True, forceinline=True)
def in_range(x):
    """Whether :func:`sincos` takes ``x``: ``|x|`` not beyond :data:`MAX_ARG` (a NaN is taken:
    it gives NaN there as in the C library)."""
    return not abs(x) > MAX_ARG


@njit(cache=True, forceinline=True)
def arm_in_range(q1, q2):
    """Whether :func:`arm_trig` takes its own path for ``q1``, ``q2`` (and ``q1 + q2``)."""
    return in_range(q1) and in_range(q2) and in_range(q1 + q2)


@njit(cache=True, forceinline=True)
def sin(x):
    """``sin x``: :func:`sincos` within :data:`MAX_ARG`, the C library's beyond it."""
    if not in_range(x):
        return math.sin(x)
    return sincos(x)[0]


@njit(cache=True, forceinline=True)
def arm_trig(q1, q2):
    """The two-link arm's trigonometry ``(cos q1, cos q2, sin q2, cos(q1 + q2))``.

    Within :data:`MAX_ARG` (for ``q1``, ``q2`` and ``q1 + q2``) :func:`sincos` of ``q1`` and
    ``q2`` and ``cos(q1 + q2) = cos q1 cos q2 - sin q1 sin q2``; beyond it, the C library's
    four functions (the SIMD lanes take the same branch per lane)."""
    if not arm_in_range(q1, q2):
        return math.cos(q1), math.cos(q2), math.sin(q2), math.cos(q1 + q2)
    s1, c1 = sincos(q1)
    s2, c2 = sincos(q2)
    return c1, c2, s2, c1 * c2 - s1 * s2
