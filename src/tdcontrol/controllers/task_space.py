"""Task-space (operational-space) forms of the TDC family: the end effector tracks ``x_d(t)``.

The sliding surface and the reaching law act on the end-effector error ``e = x_d - x`` [m]
(and, optionally, on an orientation error written as a rotation vector), the time delay
estimate stays in joint space, eq. (4), and the task acceleration is resolved into joint
accelerations through the Jacobian:

.. math::
    \\ddot q^* = J^{+}\\big(\\ddot x^* - \\dot J \\dot q\\big)
               + \\big(I - J^{+} J\\big)\\,\\ddot q_0,\\qquad
    \\tau = \\bar M \\ddot q^* + \\hat h,\\qquad
    \\hat h = \\tau(t - L) - \\bar M \\ddot q(t - L)

with the damped least-squares inverse ``J+ = J^T (J J^T + lambda^2 I)^-1`` (``damping =
lambda`` [m]; bounded near singularities, see :func:`tdcontrol.kinematics.damped_pinv`) and the
posture task ``ddq_0 = posture_kp (q_p - q) - posture_kd dq`` in the nullspace of the task
(``q_p`` defaults to the configuration at :meth:`reset`; it keeps a redundant arm's self-motion
from drifting). ``ddx*`` is the joint-space law of the paper with ``q`` replaced by ``x``:

* ``TaskSpaceTDC``, eq. (6): ``ddx* = ddx_d + kp e + kd de``;
* ``TaskSpaceNTSM``, eq. (38): ``ddx* = ddx_d + N + rho2 sat(s / phi)``;
* ``TaskSpaceCNTSM``, eq. (37): ``ddx* = ddx_d + N + rho1 s + rho2 sat(sig(s)^beta / phi^beta)``;
* ``TaskSpaceANTSM``, eqs. (39) / (11): CNTSM plus ``K_hat sat(s / phi)`` (or the sign form),
  ``K_hat`` adapted by eq. (10) per task coordinate and clamped to ``[K_min, K_max]``;

where ``s = e + k sig(de)^a`` (eq. 7) and ``N = sig(de)^(2-a) / (a k)``. With an exact TDE and a
full-rank Jacobian (``lambda = 0``) the task error obeys eq. (15) in task space,
``dde + N + rho1 s + ... = 0``.

The controllers are model-free in the dynamics: they are handed a
:class:`~tdcontrol.kinematics.Kinematics` (no masses), never a plant. Only
:class:`TaskSpaceComputedTorque`, the model-based baseline, is handed a model explicitly.

The joint-space part runs in the same compiled kernel as the joint-space TDC family: the TDE,
the torque limit and the handling of bad measurements are those of
:func:`tdcontrol.controllers.kernels.controller_step`, fed ``ddq*`` as its acceleration
command with zero joint gains.

**What is compiled.** For the model-free forms (TDC, NTSM, CNTSM, ANTSM) with ``damping > 0``
and a kinematics that offers a compiled form
(:meth:`~tdcontrol.kinematics.Kinematics.compiled_handles`: the closed form of
:class:`~tdcontrol.kinematics.TwoLinkKinematics`, and MuJoCo's kinematics, which calls the
engine's ``mj_kinematics``, ``mj_comPos``, ``mj_comVel``, ``mj_jac`` and ``mj_jacDot`` from
compiled code), the whole sample is one compiled call (``controllers/_task_kernels.py``):
kinematics, task error, the law of :func:`tdcontrol.controllers.laws.task_bracket`, the damped
least-squares resolution (a Cholesky solve of ``J J^T + lambda^2 I``), the posture task and the
joint kernel: 7.7 to 9.7 us per ``TaskSpaceANTSM.step`` for the Panda from Python against 290
to 460 us for the Python path, measured side by side on a loaded 2-core machine
(``python -m tdcontrol.studies.bench_task``); :attr:`TaskSpaceController.compiled_step` says
which path a controller took at :meth:`~TaskSpaceController.reset`. The torques equal the
Python path's to rounding (the tests hold them to ``1e-12`` of the largest torque along closed
loops; measured 1e-13 or less). A user's :class:`~tdcontrol.kinematics.Kinematics` subclass,
``damping = 0`` (the SVD pseudo-inverse) and :class:`TaskSpaceComputedTorque` (model-based: it
calls its model every sample) keep the task-space part in Python. Either way ``simulate`` runs
these controllers through its stepping loop (on any plant), which calls :meth:`step`, rather
than its fused loop.
"""

from __future__ import annotations

import numpy as np

from .. import _validate as v
from ..errors import ParameterError, ParameterTypeError, ShapeError
from ..kinematics import Kinematics, damped_pinv, rotation_error
from . import _task_kernels as TK
from . import kernels as K
from . import laws as LW
from .antsm import ANTSM, adaptive_gains
from .base import Controller, _tde_params
from .baselines import ComputedTorque, check_model
from .cntsm import CNTSM, reaching_gains
from .ntsm import NTSM, surface_gains
from .tdc import TDC

__all__ = ["TaskSpaceController", "TaskSpaceTDC", "TaskSpaceNTSM", "TaskSpaceCNTSM",
           "TaskSpaceANTSM", "TaskSpaceComputedTorque", "task_acceleration"]

_F64 = np.dtype(np.float64)


# The task-space law names of :func:`task_acceleration`: (law code, sgn switching).
_TASK_LAWS = {"tdc": (LW.LAW_TDC, False), "ntsm": (LW.LAW_NTSM, False),
              "cntsm": (LW.LAW_CNTSM, False), "antsm": (LW.LAW_ANTSM, False),
              "antsm-sign": (LW.LAW_ANTSM, True)}
# The gains of the laws by paper name, and their rows of the gain array (.laws).
_GAIN_ROWS = {"k": LW.G_K, "a": LW.G_A, "rho1": LW.G_RHO1, "rho2": LW.G_RHO2,
              "beta": LW.G_BETA, "phi": LW.G_PHI, "kp": LW.G_KP, "kd": LW.G_KD,
              "eta": LW.G_ETA, "Delta": LW.G_DELTA, "K_min": LW.G_KMIN, "K_max": LW.G_KMAX}


def _gain_array(g: dict, m: int) -> np.ndarray:
    """The gains ``g`` (by paper name, each shape (m,) or a scalar) as the rows of
    :func:`tdcontrol.controllers.laws.task_bracket`; a gain the law does not read is 0."""
    rows = np.zeros((LW.NG, m))
    for name, row in _GAIN_ROWS.items():
        if name in g and g[name] is not None:
            rows[row] = g[name]
    return rows


def task_acceleration(law: str, g: dict, e, de, ddx_d, K_hat=None) -> tuple:
    """The desired task acceleration ``ddx*`` of the paper's laws on a task error: the laws of
    :mod:`tdcontrol.controllers.laws`, one task coordinate at a time.

    Args:
        law: ``"tdc"`` (eq. 6), ``"ntsm"`` (eq. 38), ``"cntsm"`` (eq. 37), ``"antsm"`` (eq. 39)
            or ``"antsm-sign"`` (eq. 11).
        g: the gains by their paper names, each shape (m,).
        e, de: task error ``x_d - x`` and its rate, shape (m,). ddx_d: reference acceleration.
        K_hat: the adaptive gain (ANTSM only), shape (m,).

    Returns:
        ``(ddx*, s)``; ``s`` (eq. 7) is NaN for ``"tdc"``.
    """
    code, sign_switch = _TASK_LAWS[law]
    e = np.ascontiguousarray(e, dtype=float)
    m = e.shape[0]
    K = np.full(m, np.nan) if K_hat is None else np.ascontiguousarray(K_hat, dtype=float)
    acc, s, K_next = np.empty(m), np.empty(m), np.empty(m)
    LW.task_bracket(code, sign_switch, 0.0, _gain_array(g, m), e,
                    np.ascontiguousarray(de, dtype=float),
                    np.ascontiguousarray(ddx_d, dtype=float), K, acc, s, K_next)
    return acc, s


class TaskSpaceController(Controller):
    """Shared machinery of the task-space controllers (see the module docstring).

    ``step(t, q_meas, dq_meas, ref)`` takes ``ref = (x_d, dx_d, ddx_d)``: the end effector's
    desired position [m], velocity [m/s] and acceleration [m/s^2], each shape (3,) (world
    frame; only :attr:`task_axes` are tracked), or an array of shape (3, 3).

    Attributes:
        kinematics: the end effector's :class:`~tdcontrol.kinematics.Kinematics`.
        task_axes: the tracked position components (from the kinematics).
        m: task dimension: ``len(task_axes)``, plus 3 with an orientation target.
        x, x_d: end-effector position [m] measured and desired at the last sample, shape (3,).
    """

    #: simulate runs a task-space controller through its stepping loop.
    has_kernel = False
    #: The joint-space kernel law that turns ``ddq*`` into a torque.
    law = K.LAW_TDC
    #: The task-space law (:func:`task_acceleration`).
    task_law = "tdc"
    #: Whether the law may run as one compiled sample (``controllers/_task_kernels.py``)
    #: when the kinematics offers a compiled form; the model-based baseline stays in Python.
    _compiled_law = True
    #: Set before :meth:`reset` to run the Python path even where the compiled one applies
    #: (the tests and the benchmark compare the two).
    _prefer_python = False
    #: The task-space attributes that are views of ``_tfb`` (rebuilt, never pickled), and the
    #: compiled entry point (resolved at reset).
    _TASK_VIEWS = ("_law_gains", "_x", "_x_d", "_s_task", "_K_task", "_K_next", "_K_candidate",
                   "_no_K", "_task_v", "_task_s", "_dq_est", "_joint_ref", "_q_posture",
                   "posture_kp", "posture_kd", "_task_kernel", "_kin_handles")
    _VIEWS = Controller._VIEWS + _TASK_VIEWS

    def _setup_task(self, kinematics, orientation, damping, posture, posture_kp, posture_kd):
        own = type(self).__name__
        if not isinstance(kinematics, Kinematics):
            raise ParameterTypeError(
                f"{own}.kinematics must be a tdcontrol.kinematics.Kinematics, got "
                f"{type(kinematics).__name__}", owner=own, name="kinematics", value=kinematics)
        self.kinematics = kinematics
        n = v.check_int(own, "n", kinematics.n, lo=1)
        self.task_axes = tuple(int(i) for i in kinematics.task_axes)
        if orientation is not None:
            if not kinematics.has_orientation:
                raise ParameterError(
                    f"{own}.orientation needs a kinematics with orientation, "
                    f"{type(kinematics).__name__} has none", owner=own, name="orientation")
            orientation = v.check_array(own, "orientation", orientation, (3, 3))
            if not (np.allclose(orientation @ orientation.T, np.eye(3), atol=1e-6)
                    and np.linalg.det(orientation) > 0.0):
                # det R = -1 (a reflection) has no rotation vector: the error would be garbage.
                v.reject(own, "orientation", "be a proper rotation matrix (R R^T = I, det R = "
                         "+1)", orientation)
            orientation.setflags(write=False)
        self.orientation = orientation
        self.m = len(self.task_axes) + (3 if orientation is not None else 0)
        self.damping = v.check_number(own, "damping", damping, lo=0.0)
        self.posture = None if posture is None else v.check_array(own, "posture", posture, (n,))
        self.posture_kp = v.check_per_joint(own, "posture_kp", posture_kp, n, lo=0.0)
        self.posture_kd = v.check_per_joint(own, "posture_kd", posture_kd, n, lo=0.0)
        return n

    def _finish_setup(self):
        """Task-space buffers, after :meth:`Controller._setup`: every task-space array is a
        view of one flat buffer ``_tfb`` (``_task_kernels.task_buffers``), which the
        Python path and the compiled sample share."""
        self._task_ref = np.zeros((3, 3))
        # K_hat exists for the adaptive forms only (K0 defaults to K_min there).
        self._has_K = getattr(self, "K0", None) is not None
        self._tib = self._tfb = None
        self._kin_handles = None
        kp, kd = self.posture_kp, self.posture_kd  # the validated gains, before their views
        self._build_task_buffers(None)
        tfb, regions = self._tfb, self._regions
        for name, value in (("damping", self.damping),
                            ("gains", _gain_array(self._task_gains(), self.m).ravel()),
                            ("posture_kp", kp), ("posture_kd", kd),
                            ("R_d", np.eye(3).ravel() if self.orientation is None
                             else self.orientation.ravel()),
                            ("x", np.nan), ("x_d", np.nan), ("s_task", np.nan),
                            ("K_task", np.nan), ("no_K", np.nan)):
            start, size = regions[name]
            tfb[start:start + size] = value
        law = self.task_law
        if law == "antsm" and getattr(self, "switching", "sat") == "sign":
            law = "antsm-sign"
        code, sign_switch = _TASK_LAWS[law]
        tib = self._tib
        tib[TK.TI_LAW], tib[TK.TI_SIGN], tib[TK.TI_M] = code, int(sign_switch), self.m
        tib[TK.TI_NAX] = len(self.task_axes)
        tib[TK.TI_AX:TK.TI_AX + len(self.task_axes)] = self.task_axes
        tib[TK.TI_ORIENT] = int(self.orientation is not None)
        tib[TK.TI_HAS_K] = int(self._has_K)
        tib[TK.TI_ADAPTIVE] = int(bool(getattr(self, "adaptive", False)))

    #: Room for a compiled kinematics' integers and floats in a new controller's buffers
    #: (MuJoCo's takes 13 and 3): a larger one rebuilds the buffers at reset.
    _KIN_ROOM = (16, 8)

    def _build_task_buffers(self, handles):
        """Put the compiled kinematics ``handles`` (or none) into ``_tib`` and ``_tfb``: in
        place where they fit, so that the views stay; else build both anew with room for them,
        keeping what the previous buffers held, and bind the views."""
        if handles is not None and self._tfb is not None:
            tib, tfb = self._tib, self._tfb
            oi, of = int(tib[TK.TI_KIN_INTS]), int(tib[TK.TI_KIN_FLOATS])
            ni, nf = np.size(handles.ints), np.size(handles.floats)
            if ni <= tib.size - oi and nf <= tfb.size - of:
                tib[oi:oi + ni] = np.ravel(handles.ints)
                tfb[of:of + nf] = np.ravel(handles.floats)
                tib[TK.TI_KIN_ADDR] = int(handles.address)
                self._kin_handles = handles  # keeps the compiled function and the data alive
                return
        if handles is None:
            ints, floats = np.zeros(self._KIN_ROOM[0], dtype=np.int64), np.zeros(self._KIN_ROOM[1])
        else:
            ints, floats = handles.ints, handles.floats
        tib, tfb, regions = TK.task_buffers(self.n, self.m, ints, floats)
        if self._tfb is not None:
            end = int(tib[TK.TO_END])
            tfb[:end] = self._tfb[:end]
            tib[:TK.TI_KIN_ADDR] = self._tib[:TK.TI_KIN_ADDR]
        tib[TK.TI_KIN_ADDR] = 0 if handles is None else int(handles.address)
        self._tib, self._tfb, self._regions = tib, tfb, regions
        self._kin_handles = handles  # keeps the compiled function and the data alive
        self._bind_task_views()

    def _bind_task_views(self):
        tfb, regions = self._tfb, self._regions
        m, n = self.m, self.n

        def view(name, shape=None):
            start, size = regions[name]
            out = tfb[start:start + size]
            return out if shape is None else out.reshape(shape)

        self._law_gains = view("gains", (LW.NG, m))
        self._law_gains.setflags(write=False)
        self._x, self._x_d = view("x"), view("x_d")
        self._s_task, self._K_task = view("s_task"), view("K_task")
        self._K_next, self._K_candidate = view("K_next"), view("K_candidate")
        self._no_K, self._task_v, self._task_s = view("no_K"), view("v"), view("s")
        self._dq_est, self._joint_ref = view("dq_est"), view("joint_ref", (3, n))
        self._q_posture = view("q_posture")
        # The posture gains are views too, so that both paths read the same numbers.
        self.posture_kp, self.posture_kd = view("posture_kp"), view("posture_kd")
        self._task_kernel = None

    def _bind_compiled(self):
        """Run the sample compiled (``controllers/_task_kernels.py``) where it applies: a
        model-free law, a kinematics that offers a compiled form, ``damping > 0`` (the exact
        pseudo-inverse of ``damping = 0`` is an SVD, left to numpy), and not
        ``_prefer_python``."""
        if self._prefer_python or not self._compiled_law or self.damping <= 0.0:
            self._task_kernel = None
            return
        if self._task_kernel is not None:
            return
        handles = self.kinematics.compiled_handles()
        if handles is None:
            return
        entry = TK.task_entry()
        if entry is None:
            return
        self._build_task_buffers(handles)
        self._task_kernel = entry

    @property
    def compiled_step(self) -> bool:
        """Whether :meth:`step` runs as one compiled call (decided at :meth:`reset`): a
        model-free form with ``damping > 0`` and a kinematics with a compiled form
        (:meth:`~tdcontrol.kinematics.Kinematics.compiled_handles`: the two-link arm's,
        MuJoCo's); otherwise the task-space part runs in Python."""
        return self._task_kernel is not None

    def __setstate__(self, state):
        super().__setstate__(state)
        # The kinematics' addresses belong to the process that pickled: fetched again.
        self._build_task_buffers(None)
        if self._q0 is not None:
            self._bind_compiled()

    def _task_gains(self) -> dict:
        """The gains of :func:`task_acceleration`, by paper name."""
        return {}

    # -- the real-time interface -------------------------------------------------------------
    def reset(self, q0) -> None:
        """As :meth:`Controller.reset`; also ``K_hat = K0`` and the posture target ``q_p = q0``
        unless ``posture`` was given."""
        super().reset(q0)
        self._q_posture[:] = self._q0 if self.posture is None else self.posture
        self._s_task[:] = np.nan
        self._K_task[:] = np.nan
        self._x[:] = np.nan
        self._x_d[:] = np.nan
        if self._has_K:
            self._K_next[:] = self.K0
        start, _ = self._regions["damping"]
        self._tfb[start] = self.damping  # the compiled sample's copy, as of this reset
        self._bind_compiled()

    def step(self, t, q_meas, dq_meas=None, ref=None):
        """One control sample.

        Runs as one compiled call where :attr:`compiled_step` says so, else through the
        Python path (``_step_python``); both give the same torques to rounding.

        Args:
            t: time [s] (unused by the laws).
            q_meas: measured joint position [rad], shape (n,).
            dq_meas: measured joint velocity [rad/s], or None for backward differences.
            ref: ``(x_d, dx_d, ddx_d)`` [m], [m/s], [m/s^2], each shape (3,), or shape (3, 3).

        Returns:
            The torque [N m], shape (n,), reused by the next call (copy it to keep it).

        Raises:
            MeasurementError: a non-finite measurement with ``on_bad_measurement="raise"``
                (the state is unchanged).
        """
        if self._q0 is None:
            self.reset(q_meas)
        kernel = self._task_kernel
        if kernel is None:
            return self._step_python(t, q_meas, dq_meas, ref)
        # As Controller.step: float64 arrays go to the kernel as they are (it checks their
        # shapes and refuses a wrong one untouched); anything else is validated first.
        q = q_meas
        if type(q) is not np.ndarray or q.dtype is not _F64 or q.ndim != 1:
            q = self._as_vector(q_meas, "q_meas")
        if dq_meas is None:
            dq, dq_arg, use_dq = None, self._dq_dummy, False
        else:
            dq = dq_arg = dq_meas
            if type(dq) is not np.ndarray or dq.dtype is not _F64 or dq.ndim != 1:
                dq = dq_arg = self._as_vector(dq_meas, "dq_meas")
            use_dq = True
        xref = ref
        if type(xref) is not np.ndarray or xref.dtype is not _F64 or xref.ndim != 2:
            xref = self._pack_task_ref(ref)
        code = kernel(self._ibuf, self._fbuf, self._tib, self._tfb, q, dq_arg, use_dq, xref)
        if code != K.STEP_OK and code != K.STEP_HELD:
            self._task_failed(code, t, q, dq, dq_meas, ref, xref)
        return self._tau

    def _task_failed(self, code, t, q, dq, dq_meas, ref, xref):
        """Raise the error the Python path raises for a sample the compiled one refused (the
        state is unchanged)."""
        if code == K.STEP_BAD_SHAPE:
            # The validators name the offending argument and its shape.
            self._as_vector(q, "q_meas")
            if dq is not None:
                self._as_vector(dq, "dq_meas")
            self._pack_task_ref(ref)
            own = type(self).__name__
            raise ShapeError(f"{own}.step: inputs must have shape ({self.n},) and ref shape "
                             "(3, 3)", owner=own, name="ref")
        if code == TK.TASK_BAD_REF:
            self._bad_task_ref(t, ref, xref)
        if code == TK.TASK_NOT_FINITE:
            self._step_failed(K.STEP_NOT_FINITE, t, q, dq_meas, ref)
        self._step_failed(code, t, q, dq, self._joint_ref)

    def _bad_task_ref(self, t, ref, xref):
        own = type(self).__name__
        raise ParameterError(
            f"{own}.step: ref must contain only finite numbers, got {v.fmt(xref)} at "
            f"t = {v.fmt(t)} s; the state is unchanged. Pass on_bad_measurement='hold' to "
            "repeat the last torque instead", owner=own, name="ref", value=ref)

    def _step_python(self, t, q_meas, dq_meas=None, ref=None):
        """:meth:`step` with the task-space part in Python (any :class:`Kinematics`): the
        reference the compiled sample is tested against."""
        if self._q0 is None:
            self.reset(q_meas)
        q = self._as_vector(q_meas, "q_meas")
        dq = None if dq_meas is None else self._as_vector(dq_meas, "dq_meas")
        xref = self._pack_task_ref(ref)
        # A non-finite task reference is refused or held like a bad measurement: handed to the
        # kernel as a non-finite joint reference, which it refuses (or holds) untouched.
        ref_ok = bool(np.all(np.isfinite(xref)))
        if not ref_ok and self.on_bad_measurement == "raise":
            self._bad_task_ref(t, ref, xref)
        good = ref_ok and bool(np.all(np.isfinite(q)) and (dq is None or np.all(np.isfinite(dq))))
        if not ref_ok:
            self._joint_ref[2] = np.nan
        if good:
            use_dq = dq is not None
            x_last, x_d_last = self._x.copy(), self._x_d.copy()
            with np.errstate(all="ignore"):  # an overflow is refused or held below
                K.velocity_estimate(self.state, q, dq if use_dq else self._dq_dummy, use_dq,
                                    self.dt, self._dq_est)
                ddq_star, s, K_used = self._command(q, self._dq_est, xref)
            finite = bool(np.all(np.isfinite(ddq_star)) and np.all(np.isfinite(self._dq_est))
                          and (K_used is None or np.all(np.isfinite(self._K_candidate))))
            if not finite:
                # Finite inputs drove the task law out of floating-point range (a measurement
                # of 1e300, say): refused as the joint-space kernel refuses it, or held.
                self._x[:], self._x_d[:] = x_last, x_d_last
                if self.on_bad_measurement == "raise":
                    self._step_failed(K.STEP_NOT_FINITE, t, q, dq_meas, ref)
                good = False
                self._joint_ref[2] = np.nan  # the kernel holds the last torque
        if good:
            self._joint_ref[0] = q
            self._joint_ref[1] = self._dq_est
            self._joint_ref[2] = ddq_star
        # The kernel adds the TDE and the torque limit, or holds / raises on a bad measurement.
        held = self.bad_measurements
        tau = Controller.step(self, t, q, dq, self._joint_ref)
        # Adapt only on a step the kernel took: a held one (bad or overflowing sample) leaves
        # the task-space state as it was, like the joint-space state.
        if good and self.bad_measurements == held:
            self._s_task[:] = s
            if K_used is not None:
                self._K_task[:] = K_used
                self._adapt(s, K_used)
        return tau

    def _pack_task_ref(self, ref):
        own = type(self).__name__
        if ref is None:
            raise ParameterError(f"{own}.step: ref is required (x_d, dx_d, ddx_d)",
                                 owner=own, name="ref")
        if type(ref) is np.ndarray and ref.shape == (3, 3) and ref.dtype is _F64:
            return ref
        if len(ref) != 3:
            raise ParameterError(f"{own}.ref must hold 3 arrays (x_d, dx_d, ddx_d), "
                                 f"got {len(ref)}", owner=own, name="ref", value=ref)
        for i, part in enumerate(ref):
            self._task_ref[i] = v.check_array(own, ("x_d", "dx_d", "ddx_d")[i], part, (3,),
                                              finite=False)
        return self._task_ref

    def _task_state(self, q, dq, xref):
        """Task error, its rate, the reference acceleration, ``J`` and ``dJ/dt dq``."""
        kin = self.kinematics
        ax = list(self.task_axes)
        x = kin.position(q)
        J = kin.jacobian(q)
        if J.shape != (3, self.n):
            raise ShapeError(f"{type(kin).__name__}.jacobian: expected shape (3, {self.n}), "
                             f"got {J.shape}", owner=type(kin).__name__, name="jacobian")
        Jdq = kin.jacobian_dot_qdot(q, dq)
        self._x[:] = x
        self._x_d[:] = xref[0]
        e = xref[0, ax] - x[ax]
        de = xref[1, ax] - (J @ dq)[ax]
        dd = xref[2, ax]
        J_t, drift = J[ax], Jdq[ax]
        if self.orientation is not None:
            Jr = kin.angular_jacobian(q)
            e = np.concatenate([e, rotation_error(self.orientation, kin.rotation(q))])
            de = np.concatenate([de, -(Jr @ dq)])
            dd = np.concatenate([dd, np.zeros(3)])
            J_t = np.vstack([J_t, Jr])
            drift = np.concatenate([drift, kin.angular_jacobian_dot_qdot(q, dq)])
        return e, de, dd, J_t, drift

    def _resolve(self, q, dq, J_t, drift, ddx_star):
        """``ddq* = J+ (ddx* - dJ dq) + (I - J+ J) ddq_0`` [rad/s^2] and ``J+``."""
        J_pinv = damped_pinv(J_t, self.damping)
        ddq0 = self.posture_kp * (self._q_posture - q) - self.posture_kd * dq
        ddq = J_pinv @ (ddx_star - drift) + ddq0 - J_pinv @ (J_t @ ddq0)
        return ddq, J_pinv

    def _command(self, q, dq, xref):
        e, de, dd, J_t, drift = self._task_state(q, dq, xref)
        K_used = self._K_next.copy() if self._has_K else None
        law = self.task_law
        if law == "antsm" and getattr(self, "switching", "sat") == "sign":
            law = "antsm-sign"
        code, sign_switch = _TASK_LAWS[law]
        LW.task_bracket(code, sign_switch, self.dt, self._law_gains, e, de, dd,
                        self._no_K if K_used is None else K_used, self._task_v,
                        self._task_s, self._K_candidate)
        ddq, _ = self._resolve(q, dq, J_t, drift, self._task_v)
        return ddq, self._task_s.copy(), K_used

    def _adapt(self, s, K_used):
        """Eq. (10), computed with the law in :meth:`_command`
        (:func:`tdcontrol.controllers.laws.adapt`): the gain of the next sample."""
        if not self.adaptive:
            return
        self._K_next[:] = self._K_candidate

    # -- logged signals -----------------------------------------------------------------------
    @property
    def s(self) -> np.ndarray:
        """Task-space sliding variable of the last sample, eq. (7), shape (m,)."""
        return self._s_task

    @property
    def K_hat(self) -> np.ndarray:
        """Adaptive gain used at the last sample, eq. (10), shape (m,); NaN unless adaptive."""
        return self._K_task

    @property
    def x(self) -> np.ndarray:
        """End-effector position of the last sample [m], shape (3,)."""
        return self._x

    @property
    def x_d(self) -> np.ndarray:
        """Desired end-effector position of the last sample [m], shape (3,)."""
        return self._x_d

    def _task_params(self) -> dict:
        return {"kinematics": repr(self.kinematics), "task_axes": list(self.task_axes),
                "orientation": None if self.orientation is None else self.orientation.tolist(),
                "damping": self.damping,
                "posture": None if self.posture is None else self.posture.tolist(),
                "posture_kp": self.posture_kp.tolist(), "posture_kd": self.posture_kd.tolist()}


def _list(g: dict) -> dict:
    return {key: (val.tolist() if isinstance(val, np.ndarray) else val)
            for key, val in g.items()}


class TaskSpaceTDC(TaskSpaceController):
    """Classical TDC in task space, eq. (6) on ``e = x_d - x``:
    ``ddx* = ddx_d + kp e + kd de``, ``tau = M_bar ddq* + h_hat``.

    Args:
        kinematics: the end effector's kinematics (no dynamics).
        kp: [1/s^2], kd: [1/s], > 0, scalar or per task coordinate; defaults as :class:`TDC`.
        orientation: a constant target orientation (3, 3) tracked as well, or None.
        damping: ``lambda`` [m] of the damped least-squares inverse, >= 0 (0: the exact
            pseudo-inverse, unbounded at singularities).
        posture: nullspace posture target [rad], shape (n,); default the configuration at reset.
        posture_kp [1/s^2], posture_kd [1/s]: gains of the posture task, >= 0.
        M_bar, L, dt, accel_cutoff, tau_max, on_bad_measurement: as for :class:`TDC`.
    """

    name = "task-tdc"
    task_law = "tdc"
    law_gains = TDC.law_gains

    def __init__(self, kinematics, *, kp=100.0, kd=20.0, orientation=None, damping=1e-2,
                 posture=None, posture_kp=25.0, posture_kd=10.0, M_bar=0.05, L=None, dt=1e-3,
                 accel_cutoff=None, tau_max=None, on_bad_measurement="raise"):
        own = type(self).__name__
        n = self._setup_task(kinematics, orientation, damping, posture, posture_kp, posture_kd)
        self.kp = v.check_per_joint(own, "kp", kp, self.m, lo=0.0, lo_open=True)
        self.kd = v.check_per_joint(own, "kd", kd, self.m, lo=0.0, lo_open=True)
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement)
        self._finish_setup()

    def _task_gains(self) -> dict:
        return {"kp": self.kp, "kd": self.kd}

    def params(self) -> dict:
        return {**_list(self._task_gains()), **self._task_params(), **_tde_params(self)}


class TaskSpaceNTSM(TaskSpaceController):
    """The paper's Controller 3, eq. (38), in task space. Args as :class:`NTSM` (per task
    coordinate) plus the task options of :class:`TaskSpaceTDC`."""

    name = "task-ntsm"
    task_law = "ntsm"
    law_gains = NTSM.law_gains

    def __init__(self, kinematics, *, k=1.0, a=1.2, rho2=2.0, phi=0.05, orientation=None,
                 damping=1e-2, posture=None, posture_kp=25.0, posture_kd=10.0, M_bar=0.05,
                 L=None, dt=1e-3, accel_cutoff=None, tau_max=None, on_bad_measurement="raise"):
        own = type(self).__name__
        n = self._setup_task(kinematics, orientation, damping, posture, posture_kp, posture_kd)
        self._g = surface_gains(own, self.m, k, a, phi)
        self._g["rho2"] = v.check_per_joint(own, "rho2", rho2, self.m, lo=0.0, lo_open=True)
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement)
        self._finish_setup()

    def __getattr__(self, name):
        # The gains by their paper names (self.k, self.rho2, ...).
        g = self.__dict__.get("_g")
        if g is not None and name in g:
            return g[name]
        raise AttributeError(name)

    def _task_gains(self) -> dict:
        return self._g

    def params(self) -> dict:
        return {**_list(self._g), **self._task_params(), **_tde_params(self)}


class TaskSpaceCNTSM(TaskSpaceNTSM):
    """The paper's Controller 2, eq. (37), in task space. Args as :class:`CNTSM` (per task
    coordinate) plus the task options of :class:`TaskSpaceTDC`."""

    name = "task-cntsm"
    task_law = "cntsm"
    law_gains = CNTSM.law_gains

    def __init__(self, kinematics, *, k=1.0, a=1.2, rho1=2.0, rho2=2.0, beta=0.5, phi=0.05,
                 orientation=None, damping=1e-2, posture=None, posture_kp=25.0,
                 posture_kd=10.0, M_bar=0.05, L=None, dt=1e-3, accel_cutoff=None,
                 tau_max=None, on_bad_measurement="raise"):
        own = type(self).__name__
        n = self._setup_task(kinematics, orientation, damping, posture, posture_kp, posture_kd)
        self._g = {**surface_gains(own, self.m, k, a, phi),
                   **reaching_gains(own, self.m, rho1, rho2, beta)}
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement)
        self._finish_setup()


class TaskSpaceANTSM(TaskSpaceNTSM):
    """The paper's proposal, eqs. (39) / (11) with the adaptive law (10), in task space:
    one ``K_hat`` per task coordinate, ``K_hat(0) = K0``. Args as :class:`ANTSM` (per task
    coordinate) plus the task options of :class:`TaskSpaceTDC`."""

    name = "task-antsm"
    task_law = "antsm"
    law_gains = ANTSM.law_gains

    def __init__(self, kinematics, *, k=1.0, a=1.2, rho1=2.0, rho2=2.0, beta=0.5, eta=20.0,
                 Delta=0.002, K_min=2.0, K_max=10.0, K0=None, adaptive=True, phi=0.05,
                 switching="sat", orientation=None, damping=1e-2, posture=None,
                 posture_kp=25.0, posture_kd=10.0, M_bar=0.05, L=None, dt=1e-3,
                 accel_cutoff=None, tau_max=None, on_bad_measurement="raise"):
        own = type(self).__name__
        n = self._setup_task(kinematics, orientation, damping, posture, posture_kp, posture_kd)
        self._g = {**surface_gains(own, self.m, k, a, phi),
                   **reaching_gains(own, self.m, rho1, rho2, beta),
                   **adaptive_gains(own, self.m, eta, Delta, K_min, K_max, K0, adaptive,
                                    switching)}
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement)
        self._finish_setup()


class TaskSpaceComputedTorque(TaskSpaceController):
    """Operational-space computed torque (resolved-acceleration control) on a nominal model:

    .. math::
        \\ddot x^* = \\ddot x_d + k_p e + k_d \\dot e,\\qquad
        \\tau = \\hat M(q)\\,\\ddot q^* + \\hat C(q, \\dot q)\\dot q + \\hat G(q)
              + \\hat F_r(J^{+}\\dot x_d)

    with ``ddq*`` resolved as for the TDC forms (module docstring). With an exact model and a
    full-rank Jacobian the task error obeys ``dde + kd de + kp e = 0``, as for the classical
    operational-space formulation (Khatib 1987); the two differ only in how the nullspace is
    weighted. The friction feed-forward uses the joint velocity the reference asks for,
    ``J+ dx_d``, as :class:`ComputedTorque` uses ``dq_d``.

    Args:
        model: the nominal model (``n``, ``mass_matrix(q)``, ``bias(q, dq)``, ``friction(dq)``).
        kinematics: the end effector's kinematics.
        kp, kd, include_friction, dt, tau_max, on_bad_measurement: as for
            :class:`ComputedTorque`; orientation, damping, posture, posture_kp, posture_kd: as
            for :class:`TaskSpaceTDC`.
    """

    name = "task-computed-torque"
    law = K.LAW_COMPUTED_TORQUE
    model_based = True
    # Model-based (the model's M(q) and bias are Python calls every sample): the Python path.
    _compiled_law = False
    task_law = "tdc"
    law_gains = ComputedTorque.law_gains

    def __init__(self, model, kinematics, *, kp=100.0, kd=20.0, include_friction=True,
                 orientation=None, damping=1e-2, posture=None, posture_kp=25.0, posture_kd=10.0,
                 dt=1e-3, tau_max=None, on_bad_measurement="raise"):
        own = type(self).__name__
        self.model = check_model(own, model)
        n = self._setup_task(kinematics, orientation, damping, posture, posture_kp, posture_kd)
        if model.n != n:
            raise ShapeError(f"{own}: model has n = {model.n} joints, kinematics has {n}",
                             owner=own, name="model", value=model.n)
        self.kp = v.check_per_joint(own, "kp", kp, self.m, lo=0.0, lo_open=True)
        self.kd = v.check_per_joint(own, "kd", kd, self.m, lo=0.0, lo_open=True)
        self.include_friction = v.check_bool(own, "include_friction", include_friction)
        # No TDE: M_bar and L are placeholders the kernel never reads for this law.
        self._setup(n, dt=dt, M_bar=1.0, L=dt, accel_cutoff=None, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement)
        self._finish_setup()
        self._dq_ref = np.zeros(n)

    def _task_gains(self) -> dict:
        return {"kp": self.kp, "kd": self.kd}

    def _command(self, q, dq, xref):
        e, de, dd, J_t, drift = self._task_state(q, dq, xref)
        LW.task_bracket(LW.LAW_TDC, False, self.dt, self._law_gains, e, de, dd, self._no_K,
                        self._task_v, self._task_s, self._K_candidate)
        s = self._task_s.copy()
        ddq, J_pinv = self._resolve(q, dq, J_t, drift, self._task_v)
        dx_ref = np.concatenate([xref[1, list(self.task_axes)],
                                 np.zeros(self.m - len(self.task_axes))])
        self._dq_ref[:] = J_pinv @ dx_ref
        return ddq, s, None

    def _evaluate_model(self, q, dq, use_dq, ref):
        if not (np.all(np.isfinite(q)) and (not use_dq or np.all(np.isfinite(dq)))):
            return  # the kernel reports the bad measurement
        # ref[1] holds the velocity estimate the task law used.
        self._M_model[:] = self.model.mass_matrix(q)
        b = self.model.bias(q, ref[1])
        if self.include_friction:
            b = b + self.model.friction(self._dq_ref)
        self._b_model[:] = b

    @property
    def h_hat(self) -> np.ndarray:
        """NaN: the baseline has no TDE."""
        return self._out[2]

    def params(self) -> dict:
        return {"model": repr(self.model), "kp": self.kp.tolist(), "kd": self.kd.tolist(),
                "include_friction": self.include_friction, **self._task_params(),
                "n": self.n, "dt": self.dt,
                "tau_max": None if self.tau_max is None else self.tau_max.tolist(),
                "on_bad_measurement": self.on_bad_measurement}
