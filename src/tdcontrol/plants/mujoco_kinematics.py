"""End-effector kinematics of a MuJoCo plant: a site or a body, from the engine.

Built by :meth:`tdcontrol.plants.MujocoPlant.kinematics`. It runs MuJoCo's kinematic stages
only (``mj_kinematics``, ``mj_comPos``, ``mj_comVel``) on a private ``MjData`` of the model
without the payload, so it never touches the simulated state and reads no dynamics: what a
task-space TDC controller may know of the arm.

Its compiled form (:meth:`MujocoKinematics.compiled_handles`, see :mod:`tdcontrol.kinematics`)
calls the same C functions of the engine from compiled code, on the same private ``MjData``:
``mj_kinematics``, ``mj_comPos``, ``mj_comVel``, then ``mj_jac`` and ``mj_jacDot`` at the same
point, once per sample (the Python methods run the stages again for each quantity), so it
gives the same numbers as the methods up to the order of the sums in ``dJ dq``.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import carray, cfunc, config, types
from numba.extending import intrinsic

from .. import _validate as v
from ..errors import ParameterError
from ..kinematics import (
    KIN_ORIENTATION,
    KINEMATICS_SIGNATURE,
    OUT_R,
    OUT_X,
    Kinematics,
    KinematicsHandles,
    out_layout,
)

__all__ = ["MujocoKinematics"]

_OWNER = "MujocoKinematics"


class MujocoKinematics(Kinematics):
    """The position, orientation and Jacobians of a site or body of a MuJoCo model.

    ``jacobian_dot_qdot`` is exact: ``mj_jacDot`` (MuJoCo >= 3.1) times ``dq``; with older
    MuJoCo the central difference of :meth:`Kinematics.jacobian_dot_qdot`.

    Args:
        mujoco: the ``mujoco`` module. model: the ``MjModel`` (read, never changed).
        site: name of a site, or None. body: name of a body (used when ``site`` is None).
        offset: a point fixed in the body [m], shape (3,), for ``body`` (default its origin).
    """

    has_orientation = True

    def __init__(self, mujoco, model, *, site: str | None = None, body: str | None = None,
                 offset=(0.0, 0.0, 0.0)):
        self._mj = mujoco
        self._m = model
        self._d = mujoco.MjData(model)
        self.n = int(model.nv)
        if site is not None:
            names = [model.site(i).name for i in range(model.nsite)]
            site = v.check_choice(_OWNER, "site", site, names)
            self._site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
            self._body = int(model.site_bodyid[self._site])
        elif body is not None:
            names = [model.body(i).name for i in range(model.nbody)]
            body = v.check_choice(_OWNER, "body", body, names)
            self._site = -1
            self._body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        else:
            raise ParameterError(f"{_OWNER}: give a site or a body", owner=_OWNER, name="site")
        self.site, self.body = site, body
        self.offset = v.check_array(_OWNER, "offset", offset, (3,))
        if site is not None and np.any(self.offset != 0.0):
            v.reject(_OWNER, "offset", "be zero for a site (a site is its own point)",
                     self.offset)
        self._jacp = np.zeros((3, self.n))
        self._jacr = np.zeros((3, self.n))
        self._has_jacdot = hasattr(mujoco, "mj_jacDot")
        # Whether the position stages have run for the data's qpos (by _update or by the
        # compiled sample, which both leave the stages current for the qpos they wrote).
        self._staged = False

    def __repr__(self):
        where = f"site={self.site!r}" if self.site is not None else f"body={self.body!r}"
        return f"MujocoKinematics({where}, n={self.n})"

    def _update(self, q, dq=None):
        d = self._d
        q = v.check_array(_OWNER, "q", q, (self.n,))
        if dq is None and self._staged and np.array_equal(q, d.qpos):
            return  # the position stages are current (position, then jacobian, same q)
        d.qpos[:] = q
        d.qvel[:] = 0.0 if dq is None else v.check_array(_OWNER, "dq", dq, (self.n,))
        self._mj.mj_kinematics(self._m, d)
        self._mj.mj_comPos(self._m, d)
        if dq is not None:
            self._mj.mj_comVel(self._m, d)
        self._staged = True

    def _point(self):
        d = self._d
        if self._site >= 0:
            return d.site_xpos[self._site].copy()
        return d.xpos[self._body] + d.xmat[self._body].reshape(3, 3) @ self.offset

    def position(self, q) -> np.ndarray:
        self._update(q)
        return self._point()

    def rotation(self, q) -> np.ndarray:
        self._update(q)
        d = self._d
        mat = d.site_xmat[self._site] if self._site >= 0 else d.xmat[self._body]
        return mat.reshape(3, 3).copy()

    def _jac(self):
        self._mj.mj_jac(self._m, self._d, self._jacp, self._jacr, self._point(), self._body)

    def jacobian(self, q) -> np.ndarray:
        self._update(q)
        self._jac()
        return self._jacp.copy()

    def angular_jacobian(self, q) -> np.ndarray:
        self._update(q)
        self._jac()
        return self._jacr.copy()

    def _jac_dot(self, q, dq):
        self._update(q, dq)
        self._mj.mj_jacDot(self._m, self._d, self._jacp, self._jacr, self._point(), self._body)
        return self._jacp @ self._d.qvel, self._jacr @ self._d.qvel

    def jacobian_dot_qdot(self, q, dq) -> np.ndarray:
        if not self._has_jacdot:
            return super().jacobian_dot_qdot(q, dq)
        return self._jac_dot(q, dq)[0]

    def angular_jacobian_dot_qdot(self, q, dq) -> np.ndarray:
        if not self._has_jacdot:
            return super().angular_jacobian_dot_qdot(q, dq)
        return self._jac_dot(q, dq)[1]

    def compiled_handles(self) -> KinematicsHandles | None:
        """The compiled form (module docstring) on this kinematics' private ``MjData``, or None
        where it cannot run: the engine's library (or ``mj_jacDot``) is not reachable, the
        model has joints whose position and velocity differ in size (``nq != nv``), or
        ``NUMBA_DISABLE_JIT`` is set. Valid in this process only."""
        from . import mujoco_engine

        if config.DISABLE_JIT or int(self._m.nq) != self.n:
            return None
        lib = mujoco_engine.kinematics_library(self._mj)
        if lib is None:
            return None
        d = self._d
        if self._site >= 0:
            pos, mat = d.site_xpos[self._site], d.site_xmat[self._site]
        else:
            pos, mat = d.xpos[self._body], d.xmat[self._body]
        ints = np.zeros(_MI_SIZE, dtype=np.int64)
        ints[_MI_KIN:_MI_JACDOT + 1] = lib.addresses()
        ints[_MI_MODEL] = self._m._address
        ints[_MI_DATA] = d._address
        ints[_MI_BODY] = self._body
        # The numpy arrays of MjData are views of its buffers, which stay where they are for
        # the data's life (the kinematics keeps the data).
        ints[_MI_POS] = pos.ctypes.data
        ints[_MI_MAT] = mat.ctypes.data
        ints[_MI_QPOS] = d.qpos.ctypes.data
        ints[_MI_QVEL] = d.qvel.ctypes.data
        ints[_MI_BODY_POINT] = int(self._site < 0)
        fn = _mujoco_function()
        return KinematicsHandles(address=int(fn.address), ints=ints, floats=self.offset.copy(),
                                 keep=(fn, lib, self))


# The integers of the compiled form: the five C functions (KinematicsLibrary order), mjModel*,
# mjData*, the body, the addresses of the point's position (3) and frame (9, row-major), of
# qpos and qvel, and whether the point is a body's (offset in the floats) rather than a site.
(_MI_KIN, _MI_COMPOS, _MI_COMVEL, _MI_JAC, _MI_JACDOT, _MI_MODEL, _MI_DATA, _MI_BODY, _MI_POS,
 _MI_MAT, _MI_QPOS, _MI_QVEL, _MI_BODY_POINT) = range(13)
_MI_SIZE = 13


@intrinsic
def _as_f64_pointer(typingctx, address):
    """The float64 pointer at the integer ``address``."""
    sig = types.CPointer(types.float64)(address)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        return builder.inttoptr(args[0], ir.DoubleType().as_pointer())

    return sig, codegen


@intrinsic
def _call_stage(typingctx, address, model, data):
    """``f(m, d)`` for the engine function at ``address`` (``mj_kinematics`` and the like),
    pointers given as integers."""
    sig = types.void(address, model, data)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        vp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_jacobian(typingctx, address, model, data, out, o_jacp, o_jacr, o_point, body):
    """``f(m, d, out + o_jacp, out + o_jacr, out + o_point, body)`` for ``mj_jac`` or
    ``mj_jacDot`` at ``address`` (``out`` a float64 pointer, ``body`` a C ``int``)."""
    sig = types.void(address, model, data, out, o_jacp, o_jacr, o_point, body)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        addr, m, d, buf, o_p, o_r, o_x, b = args
        vp = ir.IntType(8).as_pointer()
        dp = ir.DoubleType().as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp, dp, dp, dp, i32])
        fn = builder.inttoptr(addr, fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(m, vp), builder.inttoptr(d, vp),
                          builder.gep(buf, [o_p]), builder.gep(buf, [o_r]),
                          builder.gep(buf, [o_x]), builder.trunc(b, i32)])
        return context.get_dummy_value()

    return sig, codegen


def _mujoco_eval(ints, floats, q, dq, n, flags, out):
    """One evaluation of the compiled form (:data:`~tdcontrol.kinematics.KINEMATICS_SIGNATURE`):
    ``qpos = q``, ``qvel = dq``, the three stages, the point as :meth:`MujocoKinematics._point`
    computes it, ``mj_jac`` and ``mj_jacDot`` there, and ``dJ dq = jacDot qvel``."""
    qpos = carray(_as_f64_pointer(ints[_MI_QPOS]), (n,))
    qvel = carray(_as_f64_pointer(ints[_MI_QVEL]), (n,))
    for i in range(n):
        qpos[i] = q[i]
        qvel[i] = dq[i]
    m = ints[_MI_MODEL]
    d = ints[_MI_DATA]
    _call_stage(ints[_MI_KIN], m, d)
    _call_stage(ints[_MI_COMPOS], m, d)
    _call_stage(ints[_MI_COMVEL], m, d)
    pos = carray(_as_f64_pointer(ints[_MI_POS]), (3,))
    mat = carray(_as_f64_pointer(ints[_MI_MAT]), (9,))
    for i in range(3):
        if ints[_MI_BODY_POINT] != 0:
            out[OUT_X + i] = pos[i] + (mat[3 * i] * floats[0] + mat[3 * i + 1] * floats[1]
                                       + mat[3 * i + 2] * floats[2])
        else:
            out[OUT_X + i] = pos[i]
    orient = (flags & KIN_ORIENTATION) != 0
    if orient:
        for k in range(9):
            out[OUT_R + k] = mat[k]
    jp, jr, dp, dr, scratch, size = out_layout(n)
    body = ints[_MI_BODY]
    _call_jacobian(ints[_MI_JAC], m, d, out, jp, jr, OUT_X, body)
    _call_jacobian(ints[_MI_JACDOT], m, d, out, scratch, scratch + 3 * n, OUT_X, body)
    for r in range(6 if orient else 3):
        acc = 0.0
        for j in range(n):
            acc += out[scratch + r * n + j] * qvel[j]
        out[dp + r] = acc  # dp + 3 is dr: the rotational rows follow the translational ones


@functools.cache
def _mujoco_function():
    """The compiled :func:`_mujoco_eval` (on first use, not at import)."""
    return cfunc(KINEMATICS_SIGNATURE, cache=True)(_mujoco_eval)
