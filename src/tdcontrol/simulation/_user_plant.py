"""The fused loop for a :class:`~tdcontrol.plants.numba_plant.NumbaPlant`: the loop's body
compiled once more with the plant kernel bound to the user's functions.

The fused loop (:mod:`._loop`) calls the plant through three functions of
:mod:`tdcontrol.plants.kernels` (``plant_accel``, ``plant_terms``, ``plant_friction``), which
dispatch on the built-in plant kinds. For a plant of the user's own numba functions,
:func:`fused_loop` recompiles the loop's functions that call the plant (:data:`PLANT_CALLERS`,
and the entry point ``run_loop`` that calls them) from their Python bodies, with ``PK``
replaced by a module whose three functions call the user's; everything else (the controller
kernel, the disturbance, the metrics, the integrator) is the same code. One compilation per set
of functions, kept for the process (a closure's machine code is not cached on disk).
"""

from __future__ import annotations

import types

from numba import njit

from ..plants import kernels as PK
from . import _loop

__all__ = ["fused_loop", "PLANT_CALLERS"]

#: The functions of the fused loop that call the plant kernel, callees first (each is
#: recompiled with the rebuilt ones in its globals), then the entry point.
PLANT_CALLERS = ("_model_terms", "_start_accel", "_generic_accel", "_rk4_sample_generic",
                 "_advance", "simulate_run", "run_loop")

_FUSED: dict = {}


def _kernel_module(mass_matrix, bias, friction) -> types.ModuleType:
    """A stand-in for :mod:`tdcontrol.plants.kernels` whose plant functions call these."""

    @njit
    def plant_terms(kind, p, t, q, dq, M, b):
        Mq = mass_matrix(q, p)
        bq = bias(q, dq, p)
        for i in range(q.shape[0]):
            b[i] = bq[i]
            for j in range(q.shape[0]):
                M[i, j] = Mq[i, j]

    @njit
    def plant_friction(kind, p, dq, out):
        fr = friction(dq, p)
        for i in range(dq.shape[0]):
            out[i] = fr[i]

    @njit
    def plant_accel(kind, p, t, q, dq, tau, tau_d, M, b, out):
        # As plants.kernels.plant_accel: friction into out, then the solve of eq. (1).
        plant_terms(kind, p, t, q, dq, M, b)
        plant_friction(kind, p, dq, out)
        for i in range(q.shape[0]):
            b[i] = tau[i] - tau_d[i] - b[i] - out[i]
        return PK.solve_spd(M, b, out)

    kernels = types.ModuleType("tdcontrol_user_plant_kernels")
    # Everything else the loop names in PK (the two-link fast path's functions and constants,
    # which a user kind never takes) is the built-in module's.
    vars(kernels).update({k: v for k, v in vars(PK).items() if not k.startswith("__")})
    kernels.plant_accel, kernels.plant_terms, kernels.plant_friction = (
        plant_accel, plant_terms, plant_friction)
    return kernels


def fused_loop(mass_matrix, bias, friction):
    """``_loop.run_loop`` with the plant kernel bound to these three numba functions
    (compiled on first use, then kept for the process)."""
    key = (id(mass_matrix), id(bias), id(friction))
    if key in _FUSED:
        return _FUSED[key][0]
    rebuilt = {"PK": _kernel_module(mass_matrix, bias, friction)}
    for name in PLANT_CALLERS:
        original = getattr(_loop, name)
        body = original.py_func
        fn = types.FunctionType(body.__code__, {**body.__globals__, **rebuilt},
                                f"{name}_user", body.__defaults__, body.__closure__)
        inline = original.targetoptions.get("inline", "never")
        rebuilt[name] = njit(inline=inline)(fn)
    # Keep the functions alive with the entry, so that their ids stay theirs.
    _FUSED[key] = (rebuilt["run_loop"], (mass_matrix, bias, friction))
    return rebuilt["run_loop"]
