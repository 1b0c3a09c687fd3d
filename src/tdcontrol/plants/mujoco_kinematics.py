"""End-effector kinematics of a MuJoCo plant: a site or a body, from the engine.

Built by :meth:`tdcontrol.plants.MujocoPlant.kinematics`. It runs MuJoCo's kinematic stages
only (``mj_kinematics``, ``mj_comPos``, ``mj_comVel``) on a private ``MjData`` of the model
without the payload, so it never touches the simulated state and reads no dynamics: what a
task-space TDC controller may know of the arm.
"""

from __future__ import annotations

import numpy as np

from .. import _validate as v
from ..errors import ParameterError
from ..kinematics import Kinematics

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
        self._q_at = None

    def __repr__(self):
        where = f"site={self.site!r}" if self.site is not None else f"body={self.body!r}"
        return f"MujocoKinematics({where}, n={self.n})"

    def _update(self, q, dq=None):
        d = self._d
        q = v.check_array(_OWNER, "q", q, (self.n,))
        if dq is None and self._q_at is not None and np.array_equal(q, self._q_at):
            return  # the position stages are current (position, then jacobian, same q)
        d.qpos[:] = q
        d.qvel[:] = 0.0 if dq is None else v.check_array(_OWNER, "dq", dq, (self.n,))
        self._mj.mj_kinematics(self._m, d)
        self._mj.mj_comPos(self._m, d)
        if dq is not None:
            self._mj.mj_comVel(self._m, d)
            self._q_at = None
        else:
            self._q_at = q.copy()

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
