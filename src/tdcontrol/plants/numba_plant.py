"""The fast path for your own dynamics: a plant whose ``M(q)`` and ``C dq + G`` are numba
functions, integrated by a compiled RK4.

A :class:`~tdcontrol.plants.base.Plant` written in plain Python runs, but every RK4 stage is a
Python call. Written as ``@numba.njit`` functions of the state and a parameter vector ``p``,

.. code-block:: python

    @numba.njit
    def mass_matrix(q, p):        # -> (n, n) [kg m^2]
        ...
    @numba.njit
    def bias(q, dq, p):           # -> (n,) [N m]: C(q, dq) dq + G(q)
        ...
    @numba.njit
    def friction(dq, p):          # -> (n,) [N m] (optional)
        ...

    plant = NumbaPlant(2, mass_matrix, bias, p=[1.0, 0.8], friction=friction)

``simulate`` runs them inside the fused compiled loop, as the built-in two-link arm. The loop
calls the plant through two C callbacks (``plants.kernels.USER_TERMS_SIGNATURE`` and
``USER_FRICTION_SIGNATURE``) whose addresses lead the kernel's parameter vector, the way it
calls a user's control law (``controllers.laws.law_function``): the loop is compiled once for
every such plant and cached on disk with the rest, and a new plant compiles only its two small
callbacks (its own functions, and copying their results into the loop's arrays), on its first
``simulate``, once per process. A sample then costs about twice the built-in kernel's (the
generic array path and the functions' own array allocations); ``benchmarks/user_plants.py``
measures it against the built-in kernel and the Python plant. ``simulate_batch`` runs such
plants in its parallel kernel, as the built-in arm.

:meth:`NumbaPlant.advance` (one compiled RK4 per sample, for stepping it from Python) uses the
generic RK4 of :meth:`Plant.advance`, operation for operation, and the solve of the fused
loop (``plants.kernels.solve_spd``; numba's ``np.linalg`` would need SciPy).
"""

from __future__ import annotations

import functools

import numpy as np
from numba import carray, cfunc, njit

from .. import _validate as v
from ..errors import ParameterError, ParameterTypeError
from .base import Plant, stage_disturbances
from .kernels import (
    KIND_USER,
    USER_FRICTION_SIGNATURE,
    USER_TERMS_SIGNATURE,
    solve_spd,
)
from .rk4 import rk4_sample

__all__ = ["NumbaPlant", "KIND_USER"]

_OWN = "NumbaPlant"

# The callbacks of each set of functions, by identity, kept for the process: the compiled
# loops hold only their addresses, so the machine code must outlive every plant that uses it.
_CALLBACKS: dict = {}


def _callbacks(mass_matrix, bias, friction) -> tuple[int, int]:
    """The addresses of the ``terms`` and ``friction`` callbacks of these functions (compiled
    on first use): ``M(q)`` row-major and ``C dq + G`` into the loop's arrays, ``Fr(dq)``."""
    key = (id(mass_matrix), id(bias), id(friction))
    if key not in _CALLBACKS:

        @cfunc(USER_TERMS_SIGNATURE)
        def terms(q_ptr, dq_ptr, p_ptr, n, n_p, M_ptr, b_ptr):
            q = carray(q_ptr, (n,))
            dq = carray(dq_ptr, (n,))
            p = carray(p_ptr, (n_p,))
            M = carray(M_ptr, (n, n))
            b = carray(b_ptr, (n,))
            Mq = mass_matrix(q, p)
            bq = bias(q, dq, p)
            for i in range(n):
                b[i] = bq[i]
                for j in range(n):
                    M[i, j] = Mq[i, j]

        @cfunc(USER_FRICTION_SIGNATURE)
        def fr(dq_ptr, p_ptr, n, n_p, out_ptr):
            dq = carray(dq_ptr, (n,))
            p = carray(p_ptr, (n_p,))
            out = carray(out_ptr, (n,))
            f = friction(dq, p)
            for i in range(n):
                out[i] = f[i]

        # The functions themselves are kept too: the callbacks' code calls theirs.
        _CALLBACKS[key] = (terms, fr, (mass_matrix, bias, friction))
    terms, fr, _ = _CALLBACKS[key]
    return terms.address, fr.address


def _as_parameter(address: int) -> float:
    """An address as the float64 the kernel's parameter vector carries: exact below 2^53,
    which every user-space address of a 64-bit process is."""
    x = float(address)
    if int(x) != address:  # pragma: no cover - no 64-bit platform maps code that high
        raise RuntimeError(f"a callback's address {address:#x} is not exact as a float64")
    return x


@functools.cache
def _zero_friction(n):
    """The friction of a plant without friction: one function per ``n`` (compiled once)."""

    @njit
    def friction(dq, p):
        return np.zeros(n)

    return friction


# The stepping functions of each set of dynamics, by identity (the functions are kept in the
# value, so that an identity is never reused): a plant built again from the same functions
# compiles nothing again.
_STEPPERS: dict = {}


def _steppers(mass_matrix, bias, friction):
    """``(accel, advance)`` of these functions (:func:`_compile_rk4`), once per process."""
    key = (id(mass_matrix), id(bias), id(friction))
    if key not in _STEPPERS:
        _STEPPERS[key] = (*_compile_rk4(mass_matrix, bias, friction),
                          (mass_matrix, bias, friction))
    return _STEPPERS[key][:2]


def _compile_rk4(mass_matrix, bias, friction):
    """A compiled ``advance`` for these three functions (a closure: numba resolves the calls
    at compile time, so each set of functions gets its own machine code)."""

    @njit
    def accel(q, dq, tau, tau_d, p):
        # eq. (1): ddq = M^-1 (tau - tau_d - (C dq + G) - Fr), in the order of Plant.accel,
        # solved as the fused loop solves it (Cholesky; closed form for 2 x 2); NaN if M is
        # not positive definite (reported as divergence).
        rhs = tau - tau_d - bias(q, dq, p) - friction(dq, p)
        M = np.ascontiguousarray(mass_matrix(q, p)).copy()
        out = np.empty(rhs.shape[0])
        if not solve_spd(M, rhs, out):
            out[:] = np.nan
        return out

    @njit
    def stage_accel(ctx, t, q, dq, tau_d, out):
        tau, _, stage_d, p = ctx
        out[:] = accel(q, dq, tau, tau_d, p)
        return True, out  # a failed solve is a NaN acceleration, reported as divergence

    @njit
    def stage_disturbance(ctx, t, sub, j):
        tau, tau_d, stage_d, p = ctx
        tau_d[:] = stage_d[sub, j]
        return tau_d

    @njit
    def advance(q, dq, tau, stage_d, h, substeps, p):
        # stage_d[j, 0], [j, 1], [j, 2]: tau_d at the start, midpoint and end of substep j.
        n = q.shape[0]
        q, dq, tau_d, a1 = q.copy(), dq.copy(), stage_d[0, 0].copy(), np.empty(n)
        ctx = (tau, tau_d, stage_d, p)
        stage_accel(ctx, 0.0, q, dq, tau_d, a1)
        scratch = (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                   np.empty(n), np.empty(n), np.empty(n))
        rk4_sample(stage_accel, stage_disturbance, ctx, 0.0, h, substeps, q, dq, a1, scratch)
        return q, dq

    return accel, advance


class NumbaPlant(Plant):
    """A plant of ``n`` joints from numba-compiled dynamics (see the module notes).

    Args:
        n: number of joints.
        mass_matrix: ``@njit`` ``(q, p) -> M(q)`` [kg m^2], shape (n, n), symmetric positive
            definite.
        bias: ``@njit`` ``(q, dq, p) -> C(q, dq) dq + G(q)`` [N m], shape (n,).
        p: parameters handed to the functions (float64 array; default none).
        friction: ``@njit`` ``(dq, p) -> Fr(dq)`` [N m], shape (n,), or None (no friction).
        torque_limit: per-joint actuator limit [N m], or None.
        name: a label for reports.

    Raises:
        ParameterTypeError: a function is not numba-compiled (``numba.njit``).
    """

    def __init__(self, n: int, mass_matrix, bias, *, p=(), friction=None, torque_limit=None,
                 name: str = "numba-plant"):
        self.n = v.check_int(_OWN, "n", n, lo=1)
        for what, fn in (("mass_matrix", mass_matrix), ("bias", bias), ("friction", friction)):
            if fn is not None and not hasattr(fn, "py_func"):
                raise ParameterTypeError(
                    f"{_OWN}.{what} must be a numba.njit function (decorate it with @njit; a "
                    f"plain Python plant subclasses Plant instead), got {v.fmt(fn)}",
                    owner=_OWN, name=what, value=fn)
        self.p = np.ascontiguousarray(np.asarray(p, dtype=float).ravel())
        self.name = name
        self._fns = (mass_matrix, bias, friction if friction is not None
                     else _zero_friction(self.n))
        self._limit = (None if torque_limit is None else v.check_per_joint(
            _OWN, "torque_limit", torque_limit, self.n, lo=0.0, lo_open=True))
        self._accel, self._advance = _steppers(*self._fns)
        self._kernel_p = None

    def __repr__(self):
        return f"NumbaPlant({self.name!r}, n={self.n}, p={self.p.tolist()})"

    def kernel(self):
        """``(KIND_USER, [terms, friction, *p])``: the addresses of this plant's callbacks
        (compiled on the first call) before its parameters (``plants.kernels.KIND_USER``)."""
        if self._kernel_p is None:
            terms, fr = _callbacks(*self._fns)
            kp = np.concatenate([[_as_parameter(terms), _as_parameter(fr)], self.p])
            kp.setflags(write=False)
            self._kernel_p = kp
        return KIND_USER, self._kernel_p

    @property
    def torque_limit(self):
        return self._limit

    def mass_matrix(self, q):
        return self._fns[0](np.asarray(q, dtype=float), self.p)

    def bias(self, q, dq):
        return self._fns[1](np.asarray(q, dtype=float), np.asarray(dq, dtype=float), self.p)

    def friction(self, dq):
        return self._fns[2](np.asarray(dq, dtype=float), self.p)

    def accel(self, t, q, dq, tau, tau_d=None):
        tau_d = np.zeros(self.n) if tau_d is None else np.asarray(tau_d, dtype=float)
        return self._accel(np.asarray(q, dtype=float), np.asarray(dq, dtype=float),
                           np.asarray(tau, dtype=float), tau_d, self.p)

    def advance(self, t: float, tau, dt: float, substeps: int = 1, disturbance=None) -> tuple:
        """As :meth:`Plant.advance`, one compiled call per sample."""
        if not hasattr(self, "_state_q"):
            raise ParameterError(f"{_OWN}.advance: call reset(q0, dq0) first", owner=_OWN,
                                 name="advance")
        h = dt / substeps
        stage_d = stage_disturbances(t, h, substeps, self.n, disturbance)
        q, dq = self._advance(self._state_q, self._state_dq, np.asarray(tau, dtype=float),
                              stage_d, h, substeps, self.p)
        self._state_q, self._state_dq = q, dq
        return q.copy(), dq.copy()
