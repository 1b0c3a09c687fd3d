"""The controller interface and the shared machinery of the TDC family.

A :class:`Controller` is a thin stateful wrapper over the pure compiled kernel
:func:`tdcontrol.controllers.kernels.controller_step`: its arrays (``icfg``, ``fcfg``, ``gains``,
``M_bar``, ``state``) are all the kernel needs, so ``simulate`` runs the very same law inside its
fused loop and a user's real-time loop calls :meth:`Controller.step` at kHz rates without
allocating.

A controller never sees the plant: it gets measurements and the reference only.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _repr
from .. import _validate as v
from ..errors import MeasurementError, ParameterError, ParameterTypeError, ShapeError
from . import estimators as EST
from . import kernels as K
from .gains import defaults_for_dt
from .laws import LAWS

__all__ = ["Controller", "BAD_MEASUREMENT_POLICIES", "ESTIMATOR_OPTIONS"]

#: The keywords of the velocity estimator (``docs/estimators.md``), on every controller of the
#: TDC family and the baselines; not among ``registry.parameters`` (``velocity`` there is the
#: simulator's velocity source of ``simulate(..., velocity=)``), accepted by ``build``.
ESTIMATOR_OPTIONS = ("velocity", "velocity_options", "filtered_tde")

BAD_MEASUREMENT_POLICIES = ("raise", "hold")
_F64 = np.dtype(np.float64)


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
    #: The parameters of the law itself, as the paper names them (not the TDE's ``M_bar``,
    #: ``L`` nor the options): what tables of gains show, and what tuning searches.
    law_gains: tuple = ()
    #: True for the model-based baselines, the only controllers handed a model.
    model_based = False
    #: False for laws partly written in Python (the task-space forms): ``simulate`` then runs
    #: them through its stepping loop instead of the fused compiled loop.
    has_kernel = True
    #: A law written outside the package (``law = LAW_USER``): its
    #: :func:`~tdcontrol.controllers.laws.law_function`, and the rows of state it keeps (also
    #: those of a built-in law with a state of its own: the comparison baselines').
    law_function = None
    law_state_rows = 0

    def _setup(self, n, *, dt, M_bar, L, accel_cutoff, tau_max, on_bad_measurement,
               switching=K.SWITCH_SAT, rows=None, continuous_joints=None,
               velocity="difference", velocity_options=None, filtered_tde=False):
        """Validate the TDE settings and build the kernel arrays; ``rows`` maps ``G_*`` gain
        rows to their per-joint values; ``velocity``, ``velocity_options`` and
        ``filtered_tde`` choose the velocity and acceleration estimator
        (:mod:`.estimators`)."""
        own = type(self).__name__
        self.n = v.check_joints(own, n)
        self.dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
        self.M_bar = v.check_mass_matrix(own, "M_bar", M_bar, self.n)
        # L is a delay in seconds; one sample of dt unless given.
        self.L = self.dt if L is None else v.check_number(own, "L", L, lo=0.0, lo_open=True)
        self.delay_samples = v.check_delay_samples(own, self.L, self.dt)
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
        self.continuous_joints = self._check_continuous(own, continuous_joints)
        est = EST.check_estimator(own, velocity, velocity_options, self.n, self.dt)
        self.velocity, self.velocity_options = est.velocity, est.options
        self.filtered_tde = self._check_filtered_tde(own, filtered_tde, accel_cutoff)
        table = np.zeros((K.NG, self.n))
        table[K.G_TAU_MAX] = tau_lim
        table[K.G_WRAP] = self.continuous_joints
        table[K.G_V0:K.G_V2 + 1] = est.rows
        for row, value in (rows or {}).items():
            table[row] = value
        n = self.n
        state_rows = (K.ROW_HIST + 2 * self.delay_samples + self._user_law_rows(own)
                      + est.state_rows)
        # Every kernel array is a view into one of two flat buffers, so that step() hands the
        # compiled kernel six arguments rather than thirteen (see kernels.step_packed).
        layout = K.packed_layout(n, state_rows)
        self._ibuf = np.zeros(K.N_IBUF, dtype=np.int64)
        self._ibuf[:K.N_ICFG] = (self.law, switching, self.delay_samples,
                                 K.BAD_HOLD if self.on_bad_measurement == "hold" else K.BAD_RAISE,
                                 self._user_law_address(), est.code, int(self.filtered_tde),
                                 est.substeps)
        self._ibuf[K.N_ICFG:] = layout
        self._fbuf = np.zeros(layout[K.IB_END - K.N_ICFG])
        m_bar = self.M_bar
        self._bind_views()
        for arr, value in ((self.fcfg, (self.dt, alpha)), (self.gains, table),
                           (self.M_bar, m_bar)):
            arr.setflags(write=True)
            arr[...] = value
            arr.setflags(write=False)
        self._out[:] = np.nan
        self._ref = np.zeros((3, n))
        self._dq_dummy = np.zeros(n)
        self._q0 = None

    def _check_filtered_tde(self, own, filtered_tde, accel_cutoff) -> bool:
        """``filtered_tde``: a bool; True needs a TDE (a law with one) and ``accel_cutoff``
        (the low-pass it shares with the acceleration)."""
        on = v.check_bool(own, "filtered_tde", filtered_tde)
        if not on:
            return False
        spec = LAWS.get(self.law)
        if spec is not None and not spec.tde:
            raise ParameterError(
                f"{own}.filtered_tde applies to a law with a TDE (eq. 4); {type(self).__name__} "
                "has none", owner=own, name="filtered_tde", value=filtered_tde)
        if accel_cutoff is None:
            raise ParameterError(
                f"{own}.filtered_tde=True needs accel_cutoff [Hz]: the TDE's torque is "
                "low-passed by the filter of the acceleration estimate (without one both "
                "are unfiltered)", owner=own, name="filtered_tde", value=filtered_tde)
        return True

    @property
    def estimator_state(self) -> np.ndarray | None:
        """The velocity estimator's state after the last sample, rows position [rad],
        velocity [rad/s], acceleration [rad/s^2], shape (3, n); None for backward
        differences (``velocity="difference"``)."""
        if self.velocity == "difference":
            return None
        return self.state[-EST.EST_ROWS:]

    def _user_law_rows(self, own) -> int:
        """The state rows of the law's own (:attr:`law_state_rows`); a user law's checked with
        its function."""
        if self.law != K.LAW_USER:
            return self.law_state_rows  # a built-in law's (0 but for the comparison baselines)
        if not hasattr(self.law_function, "address"):
            raise ParameterTypeError(
                f"{own}.law_function must be a tdcontrol.controllers.laws.law_function, got "
                f"{v.fmt(self.law_function)}", owner=own, name="law_function",
                value=self.law_function)
        return v.check_int(own, "law_state_rows", self.law_state_rows, lo=0)

    def _user_law_address(self) -> int:
        """Where the kernels find a user law's compiled function (0 for the built-in laws).
        An address of this process only: re-read after unpickling."""
        return int(self.law_function.address) if self.law == K.LAW_USER else 0

    def _check_continuous(self, own, continuous_joints) -> np.ndarray:
        """The per-joint mask of continuous (unlimited, wrapping) joints, as 0.0 / 1.0."""
        if continuous_joints is None:
            return np.zeros(self.n)
        if isinstance(continuous_joints, bool):
            return np.full(self.n, float(continuous_joints))
        arr = np.asarray(continuous_joints)
        if arr.shape != (self.n,) or arr.dtype != bool:
            raise ParameterError(
                f"{own}.continuous_joints must be None, a bool or {self.n} bools (one per "
                f"joint), got {v.fmt(continuous_joints)}", owner=own, name="continuous_joints",
                value=continuous_joints)
        return arr.astype(float)

    #: The attributes that are views of ``_ibuf`` / ``_fbuf`` (rebuilt, never pickled).
    _VIEWS = ("icfg", "fcfg", "gains", "M_bar", "state", "_out", "_work", "_M_model", "_b_model",
              "_tau")

    def _bind_views(self):
        """Make the kernel arrays views of the two buffers (constants read-only)."""
        n = int(self._ibuf[K.IB_N])

        def view(index, rows):
            start = self._ibuf[index]
            return self._fbuf[start:start + rows * n].reshape(rows, n)

        self.icfg = self._ibuf[:K.N_ICFG]
        self.fcfg = self._fbuf[:K.N_FCFG]
        self.gains = view(K.IB_GAINS, K.NG)
        self.M_bar = view(K.IB_M_BAR, n)
        for arr in (self.icfg, self.fcfg, self.gains, self.M_bar):
            arr.setflags(write=False)
        self.state = view(K.IB_STATE, int(self._ibuf[K.IB_STATE_ROWS]))
        self._out = view(K.IB_OUT, 4)
        self._work = view(K.IB_WORK, 4)
        self._M_model = view(K.IB_M_MODEL, n)
        self._b_model = view(K.IB_B_MODEL, 1)[0]
        self._tau = self._out[0]
        # The compiled entry point is resolved at the first reset (it compiles on first use
        # and does not pickle).
        self._step_kernel = None

    def __getstate__(self):
        state = {key: val for key, val in self.__dict__.items() if key not in self._VIEWS}
        state["_step_kernel"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._ibuf[4] = self._user_law_address()
        self._bind_views()
        if self._q0 is not None:
            self._step_kernel = K.step_entry()

    # -- the real-time interface -------------------------------------------------------------
    def reset(self, q0) -> None:
        """Start-up (docs/reproduction.md, item 5): ``q(-1) = q(-2) = q0``, ``tau(-1) = 0``,
        ``K_hat = K0``.

        Args:
            q0: initial joint position [rad], shape (n,).
        """
        q0 = v.check_array(type(self).__name__, "q0", q0, (self.n,))
        if self._step_kernel is None:
            self._step_kernel = K.step_entry()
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
            MeasurementError: ``q_meas`` or ``dq_meas`` is not finite, or is finite but so large
                that the law's result would not be, and ``on_bad_measurement="raise"``.
            ParameterError: ``ref`` is not finite and ``on_bad_measurement="raise"``.
            ShapeError, ParameterTypeError: an input has the wrong shape or type.

        After any of these errors the controller's state is exactly as before the call; with
        ``on_bad_measurement="hold"`` a bad sample repeats the last torque instead (counted in
        :attr:`bad_measurements`). No input leaves a non-finite value in the state.

        With float64 arrays the call allocates no array: the kernel writes into the
        controller's buffers and the shapes are checked inside the compiled kernel.
        """
        if self._q0 is None:
            self._first_sample(t, q_meas)
        if type(ref) is not np.ndarray or ref.dtype is not _F64 or ref.ndim != 2:
            ref = self._pack_ref(ref)
        if type(q_meas) is not np.ndarray or q_meas.dtype is not _F64 or q_meas.ndim != 1:
            q_meas = self._as_vector(q_meas, "q_meas")
        if dq_meas is None:
            use_dq = False
            dq = self._dq_dummy
        else:
            use_dq = True
            dq = dq_meas
            if type(dq) is not np.ndarray or dq.dtype is not _F64 or dq.ndim != 1:
                dq = self._as_vector(dq_meas, "dq_meas")
        if self.model_based:
            self._evaluate_model(q_meas, dq, use_dq, ref)
        code = self._step_kernel(self._ibuf, self._fbuf, q_meas, dq, use_dq, ref)
        if code != K.STEP_OK and code != K.STEP_HELD:
            self._step_failed(code, t, q_meas, dq_meas, ref)
        return self._tau

    def _first_sample(self, t, q_meas) -> None:
        """Start at the first sample (``reset(q_meas)``); a non-finite one is a bad measurement
        like any other, under either policy (there is no torque to hold yet): the controller
        then starts at the first finite sample."""
        q_first = self._as_vector(q_meas, "q_meas")
        if not np.all(np.isfinite(q_first)):
            own = type(self).__name__
            raise MeasurementError(
                f"{own}.step: non-finite first measurement at t = {v.fmt(t)} s (q_meas = "
                f"{v.fmt(q_meas)}); the controller starts at the first finite one")
        self.reset(q_first)

    def _step_failed(self, code, t, q_meas, dq_meas, ref):
        """Raise the error of a step the kernel refused (its state is unchanged)."""
        own = type(self).__name__
        if code == K.STEP_BAD_SHAPE:
            # The validators name the offending argument and its shape.
            self._as_vector(q_meas, "q_meas")
            if dq_meas is not None:
                self._as_vector(dq_meas, "dq_meas")
            self._pack_ref(ref)
            raise ShapeError(f"{own}.step: inputs must have shape ({self.n},) "
                             f"and ref shape (3, {self.n})", owner=own, name="ref")
        if code == K.STEP_BAD_REF:
            raise ParameterError(
                f"{own}.step: ref must contain only finite numbers, got {v.fmt(ref)} at "
                f"t = {v.fmt(t)} s; the state is unchanged. Pass on_bad_measurement='hold' to "
                "repeat the last torque instead", owner=own, name="ref", value=ref)
        if code == K.STEP_NOT_FINITE:
            raise MeasurementError(
                f"{own}.step: the measurement at t = {v.fmt(t)} s (q_meas = {v.fmt(q_meas)}, "
                f"dq_meas = {v.fmt(dq_meas)}) drives the law out of floating-point range (a "
                "non-finite torque or estimate); the state is unchanged. Pass "
                "on_bad_measurement='hold' to repeat the last torque instead")
        raise MeasurementError(
            f"{own}.step: non-finite measurement at t = {v.fmt(t)} s "
            f"(q_meas = {v.fmt(q_meas)}, dq_meas = {v.fmt(dq_meas)}); the state is unchanged. "
            "Pass on_bad_measurement='hold' to repeat the last torque instead")

    def _as_vector(self, x, name):
        if type(x) is np.ndarray and x.shape == (self.n,) and x.dtype == np.float64:
            return x
        # The validator rejects strings, bools, complex numbers and wrong shapes by name;
        # non-finite values pass, for the kernel to raise or hold by the policy.
        return v.check_array(type(self).__name__, name, x, (self.n,), finite=False)

    def _pack_ref(self, ref):
        own = type(self).__name__
        if ref is None:
            raise ParameterError(f"{own}.step: ref is required "
                                 "(q_d, dq_d, ddq_d)", owner=own, name="ref")
        if isinstance(ref, np.ndarray) and ref.shape == self._ref.shape:
            self._ref[:] = v.check_array(own, "ref", ref, self._ref.shape, finite=False)
            return self._ref
        if isinstance(ref, str | bytes) or not hasattr(ref, "__len__"):
            raise ParameterTypeError(
                f"{own}.ref must be an array of shape (3, {self.n}) or 3 arrays "
                f"(q_d, dq_d, ddq_d), got {v.fmt(ref)}", owner=own, name="ref", value=ref)
        if len(ref) != 3:
            raise ParameterError(
                f"{own}.ref must hold 3 arrays (q_d, dq_d, ddq_d), "
                f"got {len(ref)}", owner=own, name="ref", value=ref)
        for i, part in enumerate(ref):
            self._ref[i] = v.check_array(own, ("q_d", "dq_d", "ddq_d")[i],
                                         part, (self.n,), finite=False)
        return self._ref

    def _evaluate_model(self, q, dq, use_dq, ref):
        """Model terms for the model-based baselines; the model-free laws skip this."""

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
        """TDE of the last sample [N m], eq. (4); NaN for the laws without a TDE (the
        model-based baselines, PID)."""
        return self._out[2]

    @property
    def K_hat(self) -> np.ndarray:
        """Adaptive gain used at the last sample, eq. (10); NaN unless adaptive."""
        return self._out[3]

    @property
    def bad_measurements(self) -> int:
        """How many bad samples were held (``on_bad_measurement="hold"``): non-finite
        measurements or references, and measurements the law could not turn into a finite
        torque."""
        return int(self.state[K.ROW_META, 1])

    def params(self) -> dict:
        """The controller's parameters by their paper names (JSON-able)."""
        raise NotImplementedError

    def __repr__(self):
        # Per-joint gains whose joints agree print as one number (see tdcontrol._repr).
        return f"{type(self).__name__}({_repr.fields(self.params())})"


def default_gains(own: str, dt, **given) -> dict:
    """``given`` with every None replaced by its default at the sample period ``dt`` [s]
    (:func:`~tdcontrol.controllers.gains.defaults_for_dt`), in the order given."""
    dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
    defaults = defaults_for_dt(given, dt)
    return {key: defaults[key] if value is None else value for key, value in given.items()}


def _estimator_params(ctrl: Controller) -> dict:
    """The velocity estimator's part of ``params()``: only what differs from the default (the
    backward differences), so that the records of a default controller stay as they were."""
    out = {}
    if ctrl.velocity != "difference":
        out["velocity"] = ctrl.velocity
        out["velocity_options"] = dict(ctrl.velocity_options)
    if ctrl.filtered_tde:
        out["filtered_tde"] = True
    return out


def _tde_params(ctrl: Controller) -> dict:
    """The TDE part of ``params()`` shared by every TDC controller (the estimator's options
    when not the default)."""
    m = ctrl.M_bar
    diag = np.diag(m)
    m_out = diag.tolist() if np.array_equal(m, np.diag(diag)) else m.tolist()
    return {"n": ctrl.n, "M_bar": m_out, "L": ctrl.L, "dt": ctrl.dt,
            "accel_cutoff": ctrl.accel_cutoff, **_loop_params(ctrl)}


def _loop_params(ctrl) -> dict:
    """The tail of ``params()`` every controller shares: the torque limit, the policy for bad
    measurements, the continuous joints (when any) and the estimator's options (when not the
    default)."""
    out = {"tau_max": None if ctrl.tau_max is None else ctrl.tau_max.tolist(),
           "on_bad_measurement": ctrl.on_bad_measurement}
    if np.any(ctrl.continuous_joints):
        out["continuous_joints"] = [bool(x) for x in ctrl.continuous_joints]
    out.update(_estimator_params(ctrl))
    return out
