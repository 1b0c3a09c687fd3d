"""The paper's 2-DOF planar arm (section 4.1), with the corrected dynamics (docs/equations.md)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import _repr
from .. import _validate as v
from ..errors import ParameterError
from . import kernels as K
from .base import Plant, stage_disturbances
from .rk4 import rk4_sample

__all__ = ["TwoLinkArm"]


class TwoLinkArm(Plant):
    """Two-link planar arm with point masses at the link tips, angles from the horizontal.

    Eqs. (34)-(36) of the paper with the errata of docs/equations.md. Defaults are the paper's
    values.

    Args:
        l1, l2: link lengths [m].
        m1, m2: tip masses [kg].
        g: gravity [m/s^2], in the plane of motion.
        Fv: viscous friction [N m s/rad], scalar or per joint.
        Fc: Coulomb friction [N m], scalar or per joint.
        payload: point mass [kg] added at the tip of link 2 from ``payload_time`` [s] on.
        payload_time: when the payload is attached [s].
    """

    n = 2

    def __init__(self, *, l1=1.0, l2=0.8, m1=1.0, m2=1.0, g=9.8, Fv=5.0, Fc=5.0,
                 payload=0.0, payload_time=0.0):
        own = "TwoLinkArm"
        self.l1 = v.check_number(own, "l1", l1, lo=0.0, lo_open=True)
        self.l2 = v.check_number(own, "l2", l2, lo=0.0, lo_open=True)
        self.m1 = v.check_number(own, "m1", m1, lo=0.0, lo_open=True)
        self.m2 = v.check_number(own, "m2", m2, lo=0.0, lo_open=True)
        self.g = v.check_number(own, "g", g)
        self.Fv = v.check_per_joint(own, "Fv", Fv, 2, lo=0.0)
        self.Fc = v.check_per_joint(own, "Fc", Fc, 2, lo=0.0)
        self.payload = v.check_number(own, "payload", payload, lo=0.0)
        self.payload_time = v.check_number(own, "payload_time", payload_time)
        p = np.empty(K.NP_TWO_LINK)
        p[K.P_L1], p[K.P_L2], p[K.P_M1], p[K.P_M2], p[K.P_G] = (
            self.l1, self.l2, self.m1, self.m2, self.g)
        p[K.P_FV1], p[K.P_FV2] = self.Fv
        p[K.P_FC1], p[K.P_FC2] = self.Fc
        p[K.P_PAYLOAD], p[K.P_PAYLOAD_T] = self.payload, self.payload_time
        p.setflags(write=False)
        self._p = p

    def __repr__(self):
        return (f"TwoLinkArm(l1={self.l1:g}, l2={self.l2:g}, m1={self.m1:g}, m2={self.m2:g}, "
                f"g={self.g:g}, Fv={_repr.value(self.Fv)}, Fc={_repr.value(self.Fc)}, "
                f"payload={self.payload:g})")

    def params(self) -> dict:
        """The arm's parameters by name (settable through the constructor)."""
        return {"l1": self.l1, "l2": self.l2, "m1": self.m1, "m2": self.m2, "g": self.g,
                "Fv": self.Fv.tolist(), "Fc": self.Fc.tolist(), "payload": self.payload,
                "payload_time": self.payload_time}

    def kernel(self):
        return K.KIND_TWO_LINK, self._p

    def _terms(self, q, dq, t):
        q = v.check_array("TwoLinkArm", "q", q, (2,))
        dq = v.check_array("TwoLinkArm", "dq", dq, (2,))
        M = np.empty((2, 2))
        b = np.empty(2)
        K.two_link_terms(self._p, t, q, dq, M, b)
        return M, b, q, dq

    def mass_matrix(self, q, t: float = np.inf) -> np.ndarray:
        """``M(q)`` [kg m^2], shape (2, 2); ``t`` [s] decides whether the payload is on."""
        return self._terms(q, np.zeros(2), t)[0]

    def friction(self, dq) -> np.ndarray:
        """``Fv dq + Fc sgn(dq)`` [N m], eq. (36)."""
        dq = v.check_array("TwoLinkArm", "dq", dq, (2,))
        return self.Fv * dq + self.Fc * np.sign(dq)

    def bias(self, q, dq, t: float = np.inf) -> np.ndarray:
        """``C(q, dq) dq + G(q)`` [N m], shape (2,), without friction."""
        return self._terms(q, dq, t)[1]

    def accel(self, t, q, dq, tau, tau_d=None) -> np.ndarray:
        """``ddq`` [rad/s^2] of eq. (1) at time ``t`` [s] (the payload counts from
        ``payload_time`` on), by the fused loop's own kernel; NaN where ``M`` is not positive
        definite. :meth:`Plant.advance <tdcontrol.plants.base.Plant.advance>` steps it."""
        d = (0.0, 0.0) if tau_d is None else tau_d
        ok, a1, a2 = K.two_link_accel(self._p, t, q[0], q[1], dq[0], dq[1], tau[0], tau[1],
                                      d[0], d[1])
        return np.array([a1, a2]) if ok else np.full(2, np.nan)

    def advance(self, t: float, tau, dt: float, substeps: int = 1, disturbance=None) -> tuple:
        """As :meth:`Plant.advance <tdcontrol.plants.base.Plant.advance>` (the same RK4 stages
        and bits), one compiled call per sample: the stepping loop of the task-space
        controllers on this arm."""
        if not hasattr(self, "_state_q"):
            raise ParameterError("TwoLinkArm.advance: call reset(q0, dq0) first",
                                 owner="TwoLinkArm", name="advance")
        h = dt / substeps
        q, dq = _advance(self._p, float(t), self._state_q, self._state_dq,
                         np.asarray(tau, dtype=float), stage_disturbances(t, h, substeps, 2,
                                                                          disturbance),
                         h, substeps)
        self._state_q, self._state_dq = q, dq
        return q.copy(), dq.copy()

    def kinematics(self):
        """The tip's kinematics (link lengths only, no dynamics), for a task-space controller."""
        from ..kinematics import TwoLinkKinematics

        return TwoLinkKinematics(self.l1, self.l2)

    def without_friction(self) -> TwoLinkArm:
        """The same arm with ``Fv = Fc = 0``."""
        return TwoLinkArm(**{**self.params(), "Fv": 0.0, "Fc": 0.0})

    def gravity(self, q, t: float = np.inf) -> np.ndarray:
        """``G(q)`` [N m], shape (2,)."""
        return self.bias(q, np.zeros(2), t)

    def coriolis_matrix(self, q, dq, t: float = np.inf) -> np.ndarray:
        """The Christoffel-symbol ``C(q, dq)`` [N m s/rad], for which ``dM/dt - 2C`` is
        skew-symmetric; ``C(q, dq) dq`` equals ``bias - gravity``."""
        q = v.check_array("TwoLinkArm", "q", q, (2,))
        dq = v.check_array("TwoLinkArm", "dq", dq, (2,))
        m2 = self.m2 + (self.payload if t >= self.payload_time else 0.0)
        hh = self.l1 * self.l2 * m2 * np.sin(q[1])
        return np.array([[-hh * dq[1], -hh * (dq[0] + dq[1])], [hh * dq[0], 0.0]])

    def energy(self, q, dq, t: float = np.inf) -> float:
        """Kinetic plus potential energy [J] (zero potential at q = 0 height)."""
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        m2 = self.m2 + (self.payload if t >= self.payload_time else 0.0)
        kinetic = 0.5 * dq @ self.mass_matrix(q, t) @ dq
        y1 = self.l1 * np.sin(q[0])
        y2 = y1 + self.l2 * np.sin(q[0] + q[1])
        return float(kinetic + self.g * (self.m1 * y1 + m2 * y2))


@njit(cache=True, inline="always")
def _stage_accel(ctx, t, q, dq, tau_d, out):
    """:meth:`TwoLinkArm.accel` for :func:`~tdcontrol.plants.rk4.rk4_sample` (NaN where ``M``
    is not positive definite, reported as divergence)."""
    p, tau, _, stage_d = ctx
    ok, a1, a2 = K.two_link_accel(p, t, q[0], q[1], dq[0], dq[1], tau[0], tau[1], tau_d[0],
                                  tau_d[1])
    out[0] = a1 if ok else np.nan
    out[1] = a2 if ok else np.nan
    return True, out


@njit(cache=True, inline="always")
def _stage_disturbance(ctx, t, sub, j):
    """``tau_d`` of stage ``j`` of substep ``sub`` from the table of
    :func:`~tdcontrol.plants.base.stage_disturbances`."""
    p, tau, tau_d, stage_d = ctx
    tau_d[0] = stage_d[sub, j, 0]
    tau_d[1] = stage_d[sub, j, 1]
    return tau_d


@njit(cache=True)
def _advance(p, t, q, dq, tau, stage_d, h, substeps):
    """``substeps`` RK4 steps of ``h`` [s] from ``t`` [s] with ``tau`` [N m] held: the new
    ``(q, dq)`` (copies; :func:`~tdcontrol.plants.rk4.rk4_sample`, the stages of
    :meth:`Plant.advance <tdcontrol.plants.base.Plant.advance>`)."""
    q, dq, tau_d, a1 = q.copy(), dq.copy(), stage_d[0, 0].copy(), np.empty(2)
    ctx = (p, tau, tau_d, stage_d)
    _stage_accel(ctx, t, q, dq, tau_d, a1)
    scratch = (np.empty(2), np.empty(2), np.empty(2), np.empty(2), np.empty(2), np.empty(2),
               np.empty(2), np.empty(2))
    rk4_sample(_stage_accel, _stage_disturbance, ctx, t, h, substeps, q, dq, a1, scratch)
    return q, dq
