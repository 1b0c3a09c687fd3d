"""MuJoCo's C entry points, for compiled code that steps the engine without Python.

The ``mujoco`` Python package ships the engine as a shared library next to its extension
modules (``libmujoco.so.<version>`` on Linux); the bindings are linked against that file, so
opening it again with :mod:`ctypes` returns the very library the bindings use, and the
functions below act on the same ``mjModel`` and ``mjData`` as ``MjModel._address`` and
``MjData._address`` point to. numba calls such ctypes functions in nopython mode when they are
passed as arguments (their addresses are then run-time values, so the calling kernel can be
cached on disk).

Pointers are declared as 64-bit integers: on the platforms where the library is found (64-bit
Linux) a pointer and an ``int64`` argument travel in the same register, and integers are what
numba passes most cheaply.
"""

from __future__ import annotations

import ctypes
import glob
import os
import struct
from dataclasses import dataclass

__all__ = ["EngineLibrary", "EngineHandles", "engine_library", "KinematicsLibrary",
           "kinematics_library"]

#: How the first engine step of a sample integrates (:attr:`EngineHandles.integrator`).
EULER, RUNGE_KUTTA, IMPLICIT = 0, 1, 2


@dataclass(frozen=True)
class EngineLibrary:
    """The engine's functions used by a compiled closed loop (ctypes function objects).

    Attributes:
        forward: ``mj_forward(m, d)``: the acceleration ``qacc`` at the current state.
        step: ``mj_step(m, d)``: one time step with the model's integrator.
        euler: ``mj_Euler(m, d)``: the semi-implicit Euler update after ``mj_forward``.
        runge_kutta: ``mj_RungeKutta(m, d, N)``: the N-stage Runge-Kutta update after
            ``mj_forward``.
        implicit: ``mj_implicit(m, d)``: the implicit (and implicitfast) update after
            ``mj_forward``.
        path: the shared library's file.
    """

    forward: object
    step: object
    euler: object
    runge_kutta: object
    implicit: object
    path: str


@dataclass(frozen=True)
class EngineHandles:
    """What a compiled loop needs to step one plant's engine: the C functions, the addresses
    of its models and data, and numpy views of the data's state arrays.

    Attributes:
        lib: the :class:`EngineLibrary`.
        integrator: ``EULER``, ``RUNGE_KUTTA`` (4 stages) or ``IMPLICIT``: what the engine's
            step does after ``mj_forward``.
        model_free, model_loaded: ``mjModel*`` without and with the payload (the same one if
            the plant has no payload).
        data: ``mjData*`` of the simulation.
        payload_time: when the loaded model takes over [s] (``inf`` without a payload).
        qpos, qvel, qacc, qfrc_applied: views of the data's arrays, shape (n,).
        torque_limit: the plant's per-joint limit [N m], shape (n,), or shape (0,) for none.
    """

    lib: EngineLibrary
    integrator: int
    model_free: int
    model_loaded: int
    data: int
    payload_time: float
    qpos: object
    qvel: object
    qacc: object
    qfrc_applied: object
    torque_limit: object


_CACHE: dict = {}


def engine_library(mujoco) -> EngineLibrary | None:
    """The engine's C functions from the shared library of the installed ``mujoco`` package,
    or None where they cannot be reached (no such file, not a 64-bit build, or bindings
    without ``_address``); callers then keep stepping through the Python bindings."""
    key = getattr(mujoco, "__file__", None)
    if key in _CACHE:
        return _CACHE[key]
    lib = None
    folder = os.path.dirname(key) if key else ""
    files = sorted(glob.glob(os.path.join(folder, "libmujoco.so*")))
    has_address = hasattr(mujoco.MjModel, "_address") and hasattr(mujoco.MjData, "_address")
    if files and has_address and struct.calcsize("P") == 8:
        try:
            lib = _bind(ctypes.CDLL(files[-1]), files[-1])
        except (OSError, AttributeError):  # not loadable here, or an entry point is missing
            lib = None
    _CACHE[key] = lib
    return lib


_PTR = ctypes.c_int64  # an MjModel*, MjData* or double* as its address


def _functions(cdll, table) -> dict:
    """``{attr: ctypes function}`` of the entry points ``(attr, C name, argument types)`` of
    ``table``, each returning void (AttributeError if one is missing)."""
    fns = {}
    for attr, name, args in table:
        fn = getattr(cdll, name)
        fn.argtypes = args
        fn.restype = None
        fns[attr] = fn
    return fns


def _bind(cdll, path: str) -> EngineLibrary:
    return EngineLibrary(path=path, **_functions(cdll, (
        ("forward", "mj_forward", (_PTR, _PTR)),
        ("step", "mj_step", (_PTR, _PTR)),
        ("euler", "mj_Euler", (_PTR, _PTR)),
        ("runge_kutta", "mj_RungeKutta", (_PTR, _PTR, ctypes.c_int)),
        ("implicit", "mj_implicit", (_PTR, _PTR)))))


@dataclass(frozen=True)
class KinematicsLibrary:
    """The engine's kinematic stages and Jacobians, for a compiled task-space sample
    (:meth:`tdcontrol.plants.mujoco_kinematics.MujocoKinematics.compiled_handles`); ctypes
    function objects of the same library as :class:`EngineLibrary`.

    Attributes:
        kinematics: ``mj_kinematics(m, d)``: global positions and orientations.
        com_pos: ``mj_comPos(m, d)``: the com-based frames and motion dofs the Jacobians read.
        com_vel: ``mj_comVel(m, d)``: the com-based velocities ``mj_jacDot`` reads.
        jac: ``mj_jac(m, d, jacp, jacr, point, body)``: the Jacobians of a point of a body.
        jac_dot: ``mj_jacDot(m, d, jacp, jacr, point, body)``: their time derivatives
            (MuJoCo >= 3.1).
        path: the shared library's file.
    """

    kinematics: object
    com_pos: object
    com_vel: object
    jac: object
    jac_dot: object
    path: str

    def addresses(self) -> tuple[int, int, int, int, int]:
        """The functions' addresses, in the order of the attributes (this process only)."""
        return tuple(int(ctypes.cast(fn, ctypes.c_void_p).value)
                     for fn in (self.kinematics, self.com_pos, self.com_vel, self.jac,
                                self.jac_dot))


_KIN_CACHE: dict = {}


def kinematics_library(mujoco) -> KinematicsLibrary | None:
    """:class:`KinematicsLibrary` of the installed ``mujoco`` package, or None where it cannot
    be reached (as :func:`engine_library`, and a MuJoCo without ``mj_jacDot``)."""
    key = getattr(mujoco, "__file__", None)
    if key in _KIN_CACHE:
        return _KIN_CACHE[key]
    lib = None
    engine = engine_library(mujoco)
    if engine is not None:
        try:
            lib = _bind_kinematics(ctypes.CDLL(engine.path), engine.path)
        except (OSError, AttributeError):
            lib = None
    _KIN_CACHE[key] = lib
    return lib


def _bind_kinematics(cdll, path: str) -> KinematicsLibrary:
    jac_args = (_PTR, _PTR, _PTR, _PTR, _PTR, ctypes.c_int)
    return KinematicsLibrary(path=path, **_functions(cdll, (
        ("kinematics", "mj_kinematics", (_PTR, _PTR)),
        ("com_pos", "mj_comPos", (_PTR, _PTR)),
        ("com_vel", "mj_comVel", (_PTR, _PTR)),
        ("jac", "mj_jac", jac_args),
        ("jac_dot", "mj_jacDot", jac_args))))
