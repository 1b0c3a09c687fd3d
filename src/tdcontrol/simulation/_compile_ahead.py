"""The first compilation of the fused loop on two cores: plant kernels in a forked child while
this process compiles the controller's.

numba compiles a function's callees one after the other, on one core, as it types the caller.
The fused loop (:func:`._loop.simulate_run_fx`) calls trees of compiled functions that do not
depend on each other: the controller's (the step of eqs. (4)-(17),
:func:`tdcontrol.controllers.kernels.controller_step` with the laws of
:mod:`tdcontrol.controllers.laws`, its reset and its velocity estimate) and the plant's. With
an empty cache, :func:`compile_ahead` forks a child that compiles part of them into numba's
cache while this process compiles the rest; the loop's own compilation then loads them from
the cache instead of compiling them. The split, by the loop's plant path
(:func:`._loop.plant_path`):

* the paper's plant path: the child compiles the plant's tree (one sample of the two-link
  arm's RK4, :func:`._loop._rk4_sample_two_link_sine`, with the dynamics and friction of
  :mod:`tdcontrol.plants.kernels`; the arm's folded constants; the sine's scalars; the nominal
  model's terms of the computed-torque law), this process the controller's;
* the other paths (one specialisation for all): the child compiles the array path of any
  plant kernel and the plant effects' (:func:`._loop._rk4_sample_generic`,
  :func:`._loop._fx_start`, :func:`._loop._fx_sample`, the kernel's acceleration, the
  disturbance, the encoder's quantisation), this process the controller's general step, the
  two-link arm's scalar path (:func:`._loop.rk4_sample_two_link`,
  :func:`._loop._start_accel_pair`), the model's terms and the Lyapunov hypothesis's
  ``M_bar^-1``.

The machine code is the same (numba links the same LLVM IR from its cache as from memory; the
study's metrics are byte-identical). Measured on a 2-core AMD EPYC, alternated with compiling
on one core: a first ``paper.run`` 8.6-12.2 s against 13.6-16.6 s; a first run of the other
paths 16.6 s against 25.0 s (``benchmarks/RESULTS.md``, round 11).

Each function is compiled for the argument types the loop passes it (the tests check that the
loop then compiles none of them). Nothing happens where forking is unsafe
(:func:`tdcontrol._fork.fork_unsafe_reason`: another thread, a numba thread pool, no ``fork``)
or with one CPU; a child that fails or takes longer than :data:`CHILD_TIMEOUT` costs only its
time, the loop compiling what it did not leave in the cache.
"""

from __future__ import annotations

import inspect
import os
import signal
import sys
import time

import numpy as np
from numba import typeof, types

from .. import _fork
from ..controllers import kernels as CK
from ..metrics import tde_inverse
from ..plants import kernels as PK
from . import _loop
from . import effects as FX

__all__ = ["compile_ahead", "controller_tree", "plant_tree", "pair_tree", "array_tree",
           "CHILD_TIMEOUT"]

#: At most this long [s] is waited for the child; it compiles in about 5 s.
CHILD_TIMEOUT = 120.0
#: The fused loop's parameter names, in order (its arguments arrive as one tuple; the loop is
#: a plain function under ``NUMBA_DISABLE_JIT``).
_LOOP_PARAMS = tuple(inspect.signature(
    getattr(_loop.simulate_run_fx, "py_func", _loop.simulate_run_fx)).parameters)


def _types(*values) -> tuple:
    """numba's types of ``values``, as the loop's typing gives them to its callees."""
    return tuple(typeof(v) for v in values)


def _scratch(n: int) -> tuple:
    """A vector, a matrix and a four-row block of ``n`` joints: the types of the loop's own
    buffers (writable, C-contiguous float64; ``_loop._buffers``)."""
    return np.empty(n), np.empty((n, n)), np.empty((4, n))


def controller_tree(loop_args: dict) -> list:
    """Compile the controller's functions as the loop calls them (compiled once, loaded from
    the cache after); returns the dispatchers."""
    a = loop_args
    vec, mat, rows = _scratch(a["q0"].shape[0])
    state, gains = a["state"], a["gains"]
    CK.controller_step.compile(_types(a["icfg"], a["fcfg"], gains, a["M_bar"], state, vec, vec,
                                      True, a["ref"][0], mat, vec, rows, rows, a["general"]))
    CK.reset_state.compile(_types(state, vec, gains))
    CK.velocity_estimate.compile(_types(state, vec, vec, True, a["dt"], vec))
    return [CK.controller_step, CK.reset_state, CK.velocity_estimate]


def plant_tree(loop_args: dict) -> list:
    """Compile the plant's functions of the paper's plant path as the loop calls them;
    returns the dispatchers."""
    a = loop_args
    p = a["p"]
    x = 0.0
    folded = PK.two_link_constants.py_func(p, False)  # its values' types: a tuple of floats
    sine = _loop._sine_scalars.py_func(a["d_amp"], a["d_omega"], a["d_phase"])
    for payload_on in (False, True):  # the loop passes constants: literal booleans
        PK.two_link_constants.compile((typeof(p), types.literal(payload_on)))
    _loop._sine_scalars.compile(_types(a["d_amp"], a["d_omega"], a["d_phase"]))
    _loop._rk4_sample_two_link_sine.compile(_types(folded, folded, p[PK.P_PAYLOAD_T], sine, x, x,
                                                   a["substeps"], *(x,) * 8))
    # The loop's first acceleration calls it too (the sample's RK4 compiled it already).
    PK.two_link_accel_folded.compile(_types(folded, *(x,) * 8))
    return [PK.two_link_constants, _loop._sine_scalars, _loop._rk4_sample_two_link_sine,
            PK.two_link_accel_folded, *_model_tree(a)]


def _model_tree(a: dict) -> list:
    """The nominal model's terms (the computed-torque law's), as the loop calls them."""
    vec, mat, _ = _scratch(a["q0"].shape[0])
    model_kind, model_p = a["model_kind"], a["model_p"]
    PK.plant_terms.compile(_types(model_kind, model_p, 0.0, vec, vec, mat, vec))
    PK.plant_friction.compile(_types(model_kind, model_p, a["ref"][0, 1], vec))
    return [PK.plant_terms, PK.plant_friction]


def _state(a: dict) -> tuple:
    """Values of the types of the loop's own state and buffers in the plant's calls: time [s],
    sample index, a vector (the state, the torque: ``q0.copy()``, ``np.empty(n)``), the
    disturbance's arrays as one tuple, a matrix, the effects' states (``_loop._fx_states``:
    four rows) and their scratch."""
    n = a["q0"].shape[0]
    vec, mat, rows = _scratch(n)
    dist = tuple(a[name] for name in ("d_amp", "d_omega", "d_phase", "d_step_t", "d_step_v",
                                      "d_table"))
    return 0.0, 0, vec, dist, mat, rows, np.empty((1, 4 * n))


def pair_tree(loop_args: dict) -> list:
    """Compile the two-link arm's scalar path under any disturbance, the model's terms and the
    Lyapunov hypothesis's ``M_bar^-1`` (the other paths' specialisation); the dispatchers."""
    a = loop_args
    t, k, vec, dist, _, _, _ = _state(a)
    p, substeps = a["p"], a["substeps"]
    _loop.rk4_sample_two_link.compile(_types(p, t, t, substeps, vec, vec, vec, vec, k, *dist))
    _loop._start_accel_pair.compile(_types(p, t, k, substeps, vec, vec, vec, *dist, vec))
    tde_inverse.compile(_types(a["M_bar"]))
    return [_loop.rk4_sample_two_link, _loop._start_accel_pair, tde_inverse, *_model_tree(a)]


def array_tree(loop_args: dict) -> list:
    """Compile the array path of any plant kernel and the plant effects' (the other paths'
    specialisation); the dispatchers."""
    a = loop_args
    t, k, vec, dist, mat, rows, fxw = _state(a)
    kind, p, substeps, eflags, eff = a["kind"], a["p"], a["substeps"], a["eflags"], a["eff"]
    stages = (vec,) * 8
    _loop._rk4_sample_generic.compile(_types(kind, p, t, t, substeps, k, vec, vec, vec, vec,
                                             *dist, vec, mat, vec, stages))
    PK.plant_accel.compile(_types(kind, p, t, vec, vec, vec, vec, mat, vec, vec))
    _loop.disturbance_at.compile(_types(t, k, *dist, vec))
    fx_common = (vec, vec, rows, vec, dist, vec, mat, vec)  # q, dq, zta, tau, dist, tau_d, Mw, bw
    _loop._fx_start.compile(_types(kind, p, eflags, eff, t, k, substeps, *fx_common, vec, fxw))
    _loop._fx_sample.compile(_types(kind, p, eflags, eff, t, t, k, substeps, *fx_common, fxw))
    FX.quantise.compile(_types(vec, eff))
    return [_loop._rk4_sample_generic, PK.plant_accel, _loop.disturbance_at, _loop._fx_start,
            _loop._fx_sample, FX.quantise]


#: The trees the child and this process compile, by the loop's plant path (the paper's or
#: not), by name: looked up when called.
_SPLIT = {True: ("plant_tree", ("controller_tree",)),
          False: ("array_tree", ("controller_tree", "pair_tree"))}


def compile_ahead(args: tuple) -> bool:
    """Before the first call of the loop with ``args`` (its argument tuple, its cache cold):
    one part of its callees in a forked child, the rest here, at once (the split by plant path
    above). Returns whether a child was forked."""
    if _fork.available_cpus() < 2 or _fork.fork_unsafe_reason() is not None:
        return False
    loop_args = dict(zip(_LOOP_PARAMS, args, strict=True))
    child, here = _SPLIT[loop_args["sine_path"] is not None]
    for stream in (sys.stdout, sys.stderr):  # what is buffered is written once, here
        if stream is not None:
            stream.flush()
    pid = os.fork()
    if pid == 0:  # the child: compile, let numba write its cache, leave at once
        code = 1
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)  # numba's warnings would land in the parent's progress line
            os.dup2(devnull, 2)
            globals()[child](loop_args)
            code = 0
        finally:
            os._exit(code)
    try:
        for tree in here:
            globals()[tree](loop_args)
    except Exception:  # noqa: BLE001 - a head start only: the loop compiles what is missing
        pass
    except BaseException:  # interrupted (Ctrl-C, the command's SIGTERM): no child left behind
        _kill(pid)
        raise
    _reap(pid)
    return True


def _reap(pid: int) -> None:
    """Wait for the child (at most :data:`CHILD_TIMEOUT`); killed when it takes longer or when
    this process is interrupted while waiting."""
    deadline = time.monotonic() + CHILD_TIMEOUT
    try:
        while time.monotonic() < deadline:
            if os.waitpid(pid, os.WNOHANG)[0]:
                return
            time.sleep(0.005)
    except ChildProcessError:  # reaped elsewhere (a SIGCHLD handler)
        return
    except BaseException:
        _kill(pid)
        raise
    _kill(pid)


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass
