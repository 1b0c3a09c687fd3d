"""The controller interface and the shared machinery of the TDC family.

A :class:`Controller` is a thin stateful wrapper over the pure compiled kernel
:func:`tdcontrol.controllers._kernels.controller_step`: its arrays (``icfg``, ``fcfg``, ``gains``,
``M_bar``, ``state``) are all the kernel needs, so ``simulate`` runs the very same law inside its
fused loop and a user's real-time loop calls :meth:`Controller.step` at kHz rates without
allocating.

A controller never sees the plant: it gets measurements and the reference only.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _validate as v
from ..errors import MeasurementError, ParameterError
from . import _kernels as K

__all__ = ["Controller", "BAD_MEASUREMENT_POLICIES"]

BAD_MEASUREMENT_POLICIES = ("raise", "hold")


class Controller:
    """Base of every controller: ``reset(q0)``, then ``step(t, q, dq, ref) -> tau`` each sample.

    Subclasses set :attr:`law` and fill their gains through :meth:`_setup`.

    Attributes:
        name: the controller's name on the command line and in files (``"antsm"``).
        n: number of joints.
        dt: sample period [s].
    """

    name = "controller"
    law = -1
    #: True for the model-based baseline, the only controller handed a model.
    model_based = False

    def _setup(self, n, *, dt, M_bar, L, accel_cutoff, tau_max, on_bad_measurement,
               switching=K.SWITCH_SAT, rows=None):
        """Validate the TDE settings and build the kernel arrays; ``rows`` maps ``G_*`` gain
        rows to their per-joint values."""
        own = type(self).__name__
        self.n = v.check_int(own, "n", n, lo=1)
        self.dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
        self.M_bar = v.check_mass_matrix(own, "M_bar", M_bar, self.n)
        self.L = v.check_number(own, "L", L, lo=0.0, lo_open=True)
        self.delay_samples = v.check_delay_samples(own, L, self.dt)
        if accel_cutoff is None:
            alpha = 1.0
        else:
            accel_cutoff = v.check_number(own, "accel_cutoff", accel_cutoff, lo=0.0,
                                          lo_open=True)
            # Exact discretisation of the first-order lag 1 / (1 + s / (2 pi f_c)).
            alpha = 1.0 - math.exp(-2.0 * math.pi * accel_cutoff * self.dt)
        self.accel_cutoff = accel_cutoff
        if tau_max is None:
            tau_lim = np.full(self.n, np.inf)
        else:
            tau_lim = np.asarray(v.check_per_joint(own, "tau_max", tau_max, self.n, lo=0.0,
                                                   lo_open=True))
        self.tau_max = None if tau_max is None else tau_lim.copy()
        self.on_bad_measurement = v.check_choice(own, "on_bad_measurement", on_bad_measurement,
                                                 BAD_MEASUREMENT_POLICIES)
        table = np.zeros((K.NG, self.n))
        table[K.G_TAU_MAX] = tau_lim
        for row, value in (rows or {}).items():
            table[row] = value
        self.gains = table
        self.icfg = np.array([self.law, switching, self.delay_samples,
                              K.BAD_HOLD if self.on_bad_measurement == "hold" else K.BAD_RAISE],
                             dtype=np.int64)
        self.fcfg = np.array([self.dt, alpha])
        for arr in (self.gains, self.icfg, self.fcfg):
            arr.setflags(write=False)
        self.state = np.zeros((K.ROW_HIST + 2 * self.delay_samples, self.n))
        self._out = np.full((4, self.n), np.nan)
        self._work = np.zeros((4, self.n))
        self._ref = np.zeros((3, self.n))
        self._M_model = np.zeros((self.n, self.n))
        self._b_model = np.zeros(self.n)
        self._dq_dummy = np.zeros(self.n)
        self._q0 = None

    # -- the real-time interface -------------------------------------------------------------
    def reset(self, q0) -> None:
        """Start-up of NOTES.md: ``q(-1) = q(-2) = q0``, ``tau(-1) = 0``, ``K_hat = K0``.

        Args:
            q0: initial joint position [rad], shape (n,).
        """
        q0 = v.check_array(type(self).__name__, "q0", q0, (self.n,))
        K.reset_state(self.state, q0, self.gains)
        self._out[:] = np.nan
        self._q0 = q0

    def step(self, t, q_meas, dq_meas=None, ref=None):
        """One control sample.

        Args:
            t: time [s] (not used by the model-free laws; kept for the interface).
            q_meas: measured position [rad], float64 shape (n,).
            dq_meas: measured velocity [rad/s], shape (n,), or None to take backward
                differences of ``q_meas``.
            ref: the reference ``(q_d, dq_d, ddq_d)``: a float64 array of shape (3, n) (fastest)
                or a sequence of three arrays of shape (n,).

        Returns:
            The torque [N m], shape (n,). The array is reused by the next call (as MuJoCo's
            ``data.ctrl``): copy it to keep it.

        Raises:
            MeasurementError: ``q_meas`` or ``dq_meas`` is not finite and
                ``on_bad_measurement="raise"``; the controller's state is unchanged.
        """
        if self._q0 is None:
            self.reset(q_meas)
        if type(ref) is not np.ndarray or ref.shape != self._ref.shape or ref.dtype != np.float64:
            ref = self._pack_ref(ref)
        q_meas = self._as_vector(q_meas, "q_meas")
        use_dq = dq_meas is not None
        dq = self._as_vector(dq_meas, "dq_meas") if use_dq else self._dq_dummy
        if self.model_based:
            self._evaluate_model(q_meas, dq, use_dq, ref)
        code = K.controller_step(self.icfg, self.fcfg, self.gains, self.M_bar, self.state,
                                 q_meas, dq, use_dq, ref, self._M_model, self._b_model,
                                 self._out, self._work)
        if code == K.STEP_BAD_MEASUREMENT:
            raise MeasurementError(
                f"{type(self).__name__}.step: non-finite measurement at t = {v.fmt(t)} s "
                f"(q_meas = {v.fmt(q_meas)}, dq_meas = {v.fmt(dq_meas)}); the state is unchanged. "
                "Pass on_bad_measurement='hold' to repeat the last torque instead")
        return self._out[0]

    def _as_vector(self, x, name):
        if type(x) is np.ndarray and x.shape == (self.n,) and x.dtype == np.float64:
            return x
        arr = np.asarray(x, dtype=float)
        if arr.shape != (self.n,):
            v.check_array(type(self).__name__, name, x, (self.n,), finite=False)
        return np.ascontiguousarray(arr)

    def _pack_ref(self, ref):
        if ref is None:
            raise ParameterError(f"{type(self).__name__}.step: ref is required "
                                 "(q_d, dq_d, ddq_d)", owner=type(self).__name__, name="ref")
        if isinstance(ref, np.ndarray) and ref.shape == self._ref.shape:
            self._ref[:] = ref
            return self._ref
        if len(ref) != 3:
            raise ParameterError(
                f"{type(self).__name__}.ref must hold 3 arrays (q_d, dq_d, ddq_d), "
                f"got {len(ref)}", owner=type(self).__name__, name="ref", value=ref)
        for i, part in enumerate(ref):
            self._ref[i] = v.check_array(type(self).__name__, ("q_d", "dq_d", "ddq_d")[i],
                                         part, (self.n,), finite=False)
        return self._ref

    def _evaluate_model(self, q, dq, use_dq, ref):
        """Model terms for the model-based baseline; the model-free laws skip this."""

    # -- logged signals -----------------------------------------------------------------------
    @property
    def tau(self) -> np.ndarray:
        """Torque of the last sample [N m], shape (n,)."""
        return self._out[0]

    @property
    def s(self) -> np.ndarray:
        """Sliding variable of the last sample, eq. (7); NaN for laws without one."""
        return self._out[1]

    @property
    def h_hat(self) -> np.ndarray:
        """TDE of the last sample [N m], eq. (4); NaN for the model-based baseline."""
        return self._out[2]

    @property
    def K_hat(self) -> np.ndarray:
        """Adaptive gain used at the last sample, eq. (10); NaN unless adaptive."""
        return self._out[3]

    @property
    def bad_measurements(self) -> int:
        """How many non-finite measurements were held (``on_bad_measurement="hold"``)."""
        return int(self.state[K.ROW_META, 1])

    def params(self) -> dict:
        """The controller's parameters by their paper names (JSON-able)."""
        raise NotImplementedError

    def __repr__(self):
        args = ", ".join(f"{k}={val!r}" for k, val in self.params().items())
        return f"{type(self).__name__}({args})"


def _tde_params(ctrl: Controller) -> dict:
    """The TDE part of ``params()`` shared by every TDC controller."""
    m = ctrl.M_bar
    diag = np.diag(m)
    m_out = diag.tolist() if np.array_equal(m, np.diag(diag)) else m.tolist()
    return {"n": ctrl.n, "M_bar": m_out, "L": ctrl.L, "dt": ctrl.dt,
            "accel_cutoff": ctrl.accel_cutoff,
            "tau_max": None if ctrl.tau_max is None else ctrl.tau_max.tolist(),
            "on_bad_measurement": ctrl.on_bad_measurement}
