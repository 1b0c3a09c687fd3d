"""Small dense linear algebra for the compiled kernels, in the numba subset (numba's own
``np.linalg`` needs SciPy and allocates).

Shared by the plants' forward dynamics (:func:`tdcontrol.plants.kernels.solve_spd`) and the
controllers' disturbance observer, which import nothing of each other.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["cholesky_solve", "cholesky_factor", "cholesky_substitute"]


@njit(cache=True, inline="always")
def cholesky_factor(A, n):
    """``A[:n, :n] = L L^T`` in place (``L`` in the lower triangle) for a symmetric positive
    definite ``A``; False if it is not (a pivot that is not > 0, NaN included)."""
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            x = A[i, j]
            for k in range(j):
                x -= A[i, k] * A[j, k]
            A[i, j] = x / d
    return True


@njit(cache=True, inline="always")
def cholesky_substitute(L, n, rhs, out):
    """``L L^T out = rhs`` for the factor of :func:`cholesky_factor`: the two triangular
    solves (``rhs`` is only read; it may not be ``out``)."""
    for i in range(n):  # L y = rhs
        x = rhs[i]
        for k in range(i):
            x -= L[i, k] * out[k]
        out[i] = x / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        x = out[i]
        for k in range(i + 1, n):
            x -= L[k, i] * out[k]
        out[i] = x / L[i, i]


@njit(cache=True)
def cholesky_solve(A, rhs, out):
    """Solve ``A x = rhs`` into ``out`` for a symmetric positive definite ``A`` (n, n) by
    Cholesky, ``A = L L^T``: ``A`` is overwritten by ``L`` (lower triangle), ``rhs`` is only
    read (it may not be ``out``). Returns False, leaving ``out`` undefined, if ``A`` is not
    positive definite (a pivot that is not > 0, NaN included)."""
    n = rhs.shape[0]
    if not cholesky_factor(A, n):
        return False
    cholesky_substitute(A, n, rhs, out)
    return True
