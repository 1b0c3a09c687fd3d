"""Baselines: the controllers a user would otherwise pick, model-based or not.

* :class:`ComputedTorque`, the model-based reference of the paper's study;
* the comparison baselines of the literature (``docs/baselines.md``), run by name but kept out
  of the paper's study: :class:`PID` (model-free, no TDE), :class:`PDGravity` (Takegaki and
  Arimoto 1981, model-based), :class:`PDNDOB` (Chen et al. 2000, model-based) and
  :class:`TDESTA` (Kali et al. 2018, TDE with a super-twisting reaching law).

Each law is written once, in :mod:`tdcontrol.controllers.laws`, and runs in the kernel of
every other law (:func:`~tdcontrol.controllers.kernels.controller_step`). A model-based
controller is handed its model explicitly, as ``model``; a model-free one never sees the plant.
Their default gains follow the rule of :mod:`tdcontrol.controllers.gains` from the values of
:data:`~tdcontrol.controllers.gains.BASELINE_DEFAULTS`.
"""

from __future__ import annotations

import numpy as np

from .. import _validate as v
from ..errors import ParameterTypeError
from . import kernels as K
from .base import Controller, _estimator_params, _loop_params, _tde_params, default_gains
from .gains import defaults_for_dt

__all__ = ["ComputedTorque", "PID", "PDGravity", "PDNDOB", "TDESTA"]


def baseline_gains(own: str, name: str, dt, **given) -> dict:
    """``given`` with every None replaced by the default of comparison baseline ``name`` at the
    sample period ``dt`` [s] (:data:`~tdcontrol.controllers.gains.BASELINE_DEFAULTS` moved by
    the rule of :mod:`tdcontrol.controllers.gains`), in the order given."""
    dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
    defaults = defaults_for_dt(given, dt, baseline=name)
    return {key: defaults[key] if value is None else value for key, value in given.items()}


def _model_params(ctrl: Controller) -> dict:
    """The structural part of ``params()`` of a model-based controller."""
    return {"n": ctrl.n, "dt": ctrl.dt,
            "tau_max": None if ctrl.tau_max is None else ctrl.tau_max.tolist(),
            "on_bad_measurement": ctrl.on_bad_measurement, **_estimator_params(ctrl)}


def _finite_measurement(q, dq, use_dq) -> bool:
    return bool(np.all(np.isfinite(q)) and (not use_dq or np.all(np.isfinite(dq))))


def check_model(own: str, model):
    """``model`` if it has what a model-based controller reads: ``n``, ``mass_matrix(q)``,
    ``bias(q, dq)`` and ``friction(dq)``."""
    for attr in ("n", "mass_matrix", "bias", "friction"):
        if not hasattr(model, attr):
            raise ParameterTypeError(
                f"{own}.model must provide n, mass_matrix(q), bias(q, dq) and friction(dq), "
                f"got {type(model).__name__} without {attr!r}",
                owner=own, name="model", value=model)
    return model


def _set_gains(ctrl, n: int, dt: float, given: dict, positive: tuple = ()) -> dict:
    """Each gain of ``given`` (name: ``(value, gain row)``; a value None takes the default of
    :func:`~.gains.baseline_gains` for ``dt``) checked per joint, > 0 for the names in
    ``positive`` and >= 0 otherwise, and set on ``ctrl`` under its name; returns the gain rows
    for ``Controller._setup``."""
    own = type(ctrl).__name__
    values = baseline_gains(own, ctrl.name, dt, **{k: val for k, (val, _row) in given.items()})
    rows = {}
    for name, value in values.items():
        checked = v.check_per_joint(own, name, value, n, lo=0.0, lo_open=name in positive)
        setattr(ctrl, name, checked)
        rows[given[name][1]] = checked
    return rows


class ComputedTorque(Controller):
    """Computed-torque (inverse dynamics) control with a PD outer loop:

    .. math:: \\tau = \\hat M(q) (\\ddot q_d + k_p e + k_d \\dot e) + \\hat C(q, \\dot q)\\dot q
              + \\hat G(q) + \\hat F_r(\\dot q)

    The friction feed-forward is evaluated at the reference velocity, ``Fr(dq_d)``, the usual
    practice: the sign of a differenced velocity flips at random near rest, and a Coulomb
    feed-forward that flips with it holds the joint stuck under zero-order hold.

    Handed a model explicitly, as ``model`` (as are :class:`PDGravity` and :class:`PDNDOB`): any
    object with ``n``, ``mass_matrix(q)``, ``bias(q, dq)`` and ``friction(dq)`` (a plant
    instance built with the *nominal* parameters, so that model error is visible). With an
    exact model the error obeys ``ddot e + kd dot e + kp e = 0`` up to the disturbance and
    sampling.

    Args:
        model: the nominal model.
        kp: [1/s^2], kd: [1/s], > 0; defaults as for :class:`TDC` (poles at -10 rad/s at 1 ms).
        include_friction: add the model's friction to the feed-forward.
        dt: sample period [s].
        tau_max, on_bad_measurement: as for :class:`TDC`.
        velocity, velocity_options: the velocity estimator, as for :class:`TDC`
            (``docs/estimators.md``); its velocity feeds the outer loop's ``de``. The model's
            ``C(q, dq) dq`` takes the backward difference: the loops evaluate the model
            before the controller's sample, where the estimator has not seen ``q(k)`` yet.
    """

    name = "computed-torque"
    law = K.LAW_COMPUTED_TORQUE
    law_gains = ("kp", "kd", "include_friction")
    model_based = True

    def __init__(self, model, *, kp=None, kd=None, include_friction=True, dt=1e-3,
                 tau_max=None, on_bad_measurement="raise", velocity="difference",
                 velocity_options=None):
        own = type(self).__name__
        self.model = check_model(own, model)
        n = v.check_int(own, "n", model.n, lo=1)
        kp, kd = default_gains(own, dt, kp=kp, kd=kd).values()
        self.kp = v.check_per_joint(own, "kp", kp, n, lo=0.0, lo_open=True)
        self.kd = v.check_per_joint(own, "kd", kd, n, lo=0.0, lo_open=True)
        self.include_friction = v.check_bool(own, "include_friction", include_friction)
        # No TDE: M_bar and L are placeholders the shared kernel never reads for this law.
        self._setup(n, dt=dt, M_bar=1.0, L=dt, accel_cutoff=None, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, velocity=velocity,
                    velocity_options=velocity_options,
                    rows={K.G_KP: self.kp, K.G_KD: self.kd})

    def _evaluate_model(self, q, dq, use_dq, ref):
        if not (np.all(np.isfinite(q)) and (not use_dq or np.all(np.isfinite(dq)))):
            return  # the kernel reports the bad measurement
        dq_est = self._work[1]
        K.velocity_estimate(self.state, q, dq, use_dq, self.dt, dq_est)
        self._M_model[:] = self.model.mass_matrix(q)
        b = self.model.bias(q, dq_est)
        if self.include_friction:
            b = b + self.model.friction(ref[1])
        self._b_model[:] = b

    def params(self) -> dict:
        return {"model": repr(self.model), "kp": self.kp.tolist(), "kd": self.kd.tolist(),
                "include_friction": self.include_friction, "n": self.n, "dt": self.dt,
                "tau_max": None if self.tau_max is None else self.tau_max.tolist(),
                "on_bad_measurement": self.on_bad_measurement, **_estimator_params(self)}


class PID(Controller):
    """PID on the joint errors, model-free and without TDE (a comparison baseline):

    .. math:: \\tau = K_p e + K_i \\int_0^t e\\,dt + K_d \\dot e

    with ``e = q_d - q``, ``de = dq_d - dq`` (``dq`` the velocity estimate: backward differences
    of ``q``, or the measured velocity), the integral by forward Euler,
    ``z(k) = z(k-1) + dt e(k)`` (``z = 0`` at :meth:`reset`; no anti-windup: with ``tau_max``
    the integral keeps growing while the torque is at its limit). Neither ``M_bar`` nor the TDE
    enters: the torque is the PID's alone, so gravity is held by the integral.

    The gains are torques, [N m/rad], [N m/(rad s)] and [N m s/rad], unlike TDC's
    ``kp`` [1/s^2], ``kd`` [1/s]. Defaults (:data:`~tdcontrol.controllers.gains.BASELINE_DEFAULTS`):
    the three poles of ``J s^3 + Kd s^2 + Kp s + Ki`` at ``-omega`` on a joint of unit inertia
    ``J = 1 kg m^2``, ``omega = 10 rad/s`` at 1 ms, the bandwidth of TDC's defaults:
    ``Kp = 3 omega^2 = 300``, ``Ki = omega^3 = 1000``, ``Kd = 3 omega = 30``; at other sample
    periods they follow :func:`~tdcontrol.controllers.gains_for_dt`
    (``omega = 10 / T_s`` rad/s). For a joint of inertia ``J`` multiply them by ``J``.

    Args:
        n: number of joints.
        Kp: proportional gain [N m/rad], > 0, scalar or per joint.
        Ki: integral gain [N m/(rad s)], >= 0 (0: PD), scalar or per joint.
        Kd: derivative gain [N m s/rad], >= 0, scalar or per joint.
        dt: sample period [s].
        tau_max: per-joint torque limit [N m] or None.
        on_bad_measurement: ``"raise"`` (MeasurementError) or ``"hold"`` (repeat the last torque).
        continuous_joints: as for :class:`~tdcontrol.controllers.TDC`.
        velocity, velocity_options: the velocity estimator of ``de``, as for
            :class:`~tdcontrol.controllers.TDC` (``docs/estimators.md``).
    """

    name = "pid"
    law = K.LAW_PID
    law_gains = ("Kp", "Ki", "Kd")
    law_state_rows = 1  # the integral of the error [rad s]

    def __init__(self, n: int = 2, *, Kp=None, Ki=None, Kd=None, dt=1e-3, tau_max=None,
                 on_bad_measurement="raise", continuous_joints=None, velocity="difference",
                 velocity_options=None):
        own = type(self).__name__
        n = v.check_joints(own, n)
        rows = _set_gains(self, n, dt, {"Kp": (Kp, K.G_KP), "Ki": (Ki, K.G_KI),
                                        "Kd": (Kd, K.G_KD)}, positive=("Kp",))
        # No TDE: the law reads neither M_bar nor L; the kernel's arrays need values (the
        # simulations log h = tau - M_bar ddq with this M_bar = I).
        self._setup(n, dt=dt, M_bar=1.0, L=None, accel_cutoff=None, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, continuous_joints=continuous_joints,
                    velocity=velocity, velocity_options=velocity_options, rows=rows)

    @property
    def integral(self) -> np.ndarray:
        """The integral of the error ``z`` [rad s] after the last sample, shape (n,)."""
        return self.state[K.ROW_HIST + 2 * self.delay_samples]

    def params(self) -> dict:
        return {"Kp": self.Kp.tolist(), "Ki": self.Ki.tolist(), "Kd": self.Kd.tolist(),
                "n": self.n, "dt": self.dt, **_loop_params(self)}


class PDGravity(Controller):
    """PD plus gravity compensation (Takegaki and Arimoto 1981), a model-based comparison
    baseline:

    .. math:: \\tau = K_p e + K_d \\dot e + \\hat G(q)

    For a set point (``dq_d = 0``) this is Takegaki and Arimoto's law
    ``tau = Kp e - Kd dq + G(q)``, under which a rigid arm without friction with an exact
    gravity model converges to the set point for any positive definite ``Kp``, ``Kd``
    (their energy-shaping argument); on a moving reference it is the usual PD plus gravity,
    which lags. ``G_hat(q)`` is the model's ``bias(q, 0)`` (``C(q, 0) 0 + G(q)``, no friction:
    a plant's ``bias`` leaves friction out, and ``Fr(0) = 0`` for the two-link arm and the
    MuJoCo plants alike), at the measured ``q``.

    Handed a model explicitly, as :class:`ComputedTorque`: ``model`` has ``n``,
    ``mass_matrix(q)``, ``bias(q, dq)`` and ``friction(dq)`` (a plant instance built with the
    *nominal* parameters, so that model error shows).

    The gains are torques, [N m/rad] and [N m s/rad]. Defaults
    (:data:`~tdcontrol.controllers.gains.BASELINE_DEFAULTS`): both poles of
    ``J s^2 + Kd s + Kp`` at ``-omega`` on a joint of unit inertia ``J = 1 kg m^2``,
    ``omega = 10 rad/s`` at 1 ms (``Kp = omega^2 = 100``, ``Kd = 2 omega = 20``, the numbers of
    TDC's defaults); at other sample periods :func:`~tdcontrol.controllers.gains_for_dt`.

    Args:
        model: the nominal model.
        Kp: [N m/rad], Kd: [N m s/rad], > 0, scalar or per joint.
        dt: sample period [s].
        tau_max, on_bad_measurement: as for :class:`ComputedTorque`.
        velocity, velocity_options: the velocity estimator of ``de``, as for
            :class:`~tdcontrol.controllers.TDC` (``docs/estimators.md``).
    """

    name = "pd-gravity"
    law = K.LAW_PD_GRAVITY
    law_gains = ("Kp", "Kd")
    model_based = True
    #: Gravity alone: the compiled loops evaluate the model without its friction.
    include_friction = False

    def __init__(self, model, *, Kp=None, Kd=None, dt=1e-3, tau_max=None,
                 on_bad_measurement="raise", velocity="difference", velocity_options=None):
        own = type(self).__name__
        self.model = check_model(own, model)
        n = v.check_int(own, "n", model.n, lo=1)
        rows = _set_gains(self, n, dt, {"Kp": (Kp, K.G_KP), "Kd": (Kd, K.G_KD)},
                          positive=("Kp", "Kd"))
        self._zero = np.zeros(n)
        # No TDE: M_bar and L are placeholders the law never reads.
        self._setup(n, dt=dt, M_bar=1.0, L=None, accel_cutoff=None, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, velocity=velocity,
                    velocity_options=velocity_options, rows=rows)

    def _evaluate_model(self, q, dq, use_dq, ref):
        if _finite_measurement(q, dq, use_dq):  # else the kernel reports the measurement
            self._b_model[:] = self.model.bias(q, self._zero)

    def params(self) -> dict:
        return {"model": repr(self.model), "Kp": self.Kp.tolist(), "Kd": self.Kd.tolist(),
                **_model_params(self)}


class PDNDOB(ComputedTorque):
    """Computed torque with the nonlinear disturbance observer of Chen, Ballance, Gawthrop and
    O'Reilly (2000), a model-based comparison baseline:

    .. math:: \\tau = \\hat M(q) (\\ddot q_d + k_p e + k_d \\dot e) + \\hat C(q, \\dot q)
              \\dot q + \\hat G(q) - \\hat d

    .. math:: \\hat d = z + p(\\dot q),\\quad
              \\dot z = -L(q) z + L(q) (\\hat C \\dot q + \\hat G - \\tau - p(\\dot q)),
              \\quad L(q) = X^{-1} \\hat M(q)^{-1},\\quad p(\\dot q) = X^{-1} \\dot q

    The observer estimates the torque the model misses, ``d = M_hat ddq + C_hat dq + G_hat -
    tau`` (Chen et al. write the arm as ``M ddq + C dq + G = tau + d``; with the package's
    eq. (1), ``M ddq + C dq + G + Fr + tau_d = tau``, an exact frictionless model sees
    ``d = -(tau_d + Fr)``), and its error obeys ``de_d/dt = -L(q) e_d`` for a constant ``d``.
    ``X^-1 = diag(X_inv)`` is Chen et al.'s simple choice of ``L``, for which ``dp/dt = L M
    ddq`` holds without the acceleration; their condition for global exponential stability,
    ``X + X^T - X^T dM/dt X > 0``, holds when ``2 min(X_inv) > ||dM/dt||`` along the motion.
    Chen et al. demonstrate the observer by estimating and compensating friction under a
    model-based controller; here the outer loop is computed torque (:class:`ComputedTorque`,
    eq. 6 on the nominal model) and, by default, friction is left to the observer.

    Sampled: ``d_hat(k) = z(k) + X_inv dq(k)`` enters the torque of sample ``k``, then
    ``z(k+1) = z(k) + dt X^-1 M_hat(q_k)^-1 (b_hat_k - tau_k - d_hat(k))`` with the torque
    applied (within ``tau_max``); ``z = 0`` at :meth:`reset`. ``dq`` is the velocity estimate.

    Args:
        model: the nominal model (as for :class:`ComputedTorque`).
        kp: [1/s^2], kd: [1/s], > 0; defaults as for :class:`ComputedTorque`.
        X_inv: the observer gain ``X^-1`` [N m s/rad], > 0, scalar or per joint (diagonal);
            default ``5 omega J`` with ``J = 1 kg m^2``, ``omega = 10 rad/s`` at 1 ms (50), so
            that the observer is five times faster than the loop on a unit inertia
            (:data:`~tdcontrol.controllers.gains.BASELINE_DEFAULTS`, scaled by
            :func:`~tdcontrol.controllers.gains_for_dt` at other periods).
        include_friction: add the model's friction at the reference velocity to ``b_hat``, as
            computed torque does (default False: the observer estimates friction, as in Chen
            et al.'s demonstration).
        dt: sample period [s].
        tau_max, on_bad_measurement, velocity, velocity_options: as for
            :class:`ComputedTorque` (the estimator's velocity feeds ``de`` and ``p(dq)``).
    """

    name = "pd-ndob"
    law = K.LAW_PD_NDOB
    law_gains = ("kp", "kd", "X_inv", "include_friction")
    law_state_rows = 2  # z, and the estimate d_hat of the last sample [N m]

    def __init__(self, model, *, kp=None, kd=None, X_inv=None, include_friction=False,
                 dt=1e-3, tau_max=None, on_bad_measurement="raise", velocity="difference",
                 velocity_options=None):
        own = type(self).__name__
        self.model = check_model(own, model)
        n = v.check_int(own, "n", model.n, lo=1)
        kp, kd = default_gains(own, dt, kp=kp, kd=kd).values()
        (X_inv,) = baseline_gains(own, self.name, dt, X_inv=X_inv).values()
        self.kp = v.check_per_joint(own, "kp", kp, n, lo=0.0, lo_open=True)
        self.kd = v.check_per_joint(own, "kd", kd, n, lo=0.0, lo_open=True)
        self.X_inv = v.check_per_joint(own, "X_inv", X_inv, n, lo=0.0, lo_open=True)
        self.include_friction = v.check_bool(own, "include_friction", include_friction)
        # No TDE: M_bar and L are placeholders the law never reads.
        self._setup(n, dt=dt, M_bar=1.0, L=None, accel_cutoff=None, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, velocity=velocity,
                    velocity_options=velocity_options,
                    rows={K.G_KP: self.kp, K.G_KD: self.kd, K.G_XINV: self.X_inv})

    @property
    def d_hat(self) -> np.ndarray:
        """The observer's estimate ``d_hat`` [N m] of the last sample, shape (n,) (zero before
        the first)."""
        return self.state[K.ROW_HIST + 2 * self.delay_samples + 1]

    def params(self) -> dict:
        return {"model": repr(self.model), "kp": self.kp.tolist(), "kd": self.kd.tolist(),
                "X_inv": self.X_inv.tolist(), "include_friction": self.include_friction,
                **_model_params(self)}


class TDESTA(Controller):
    """TDE with a super-twisting reaching law on a linear surface (Kali, Saad, Benjelloun and
    Khairallah 2018), a model-free comparison baseline:

    .. math:: \\tau = \\bar M (\\ddot q_d + \\lambda \\dot e + k_1 |s|^{1/2}
              \\operatorname{sgn}(s) + w) + \\hat h,\\quad s = \\dot e + \\lambda e,\\quad
              \\dot w = k_2 \\operatorname{sgn}(s)

    with the TDE ``h_hat = tau(t - L) - M_bar ddq(t - L)`` of eq. (4). With an exact TDE,
    ``ds/dt = -k1 |s|^(1/2) sgn(s) - w - delta`` (``delta`` the TDE error over ``M_bar``): the
    super-twisting algorithm, which drives ``s`` and ``ds/dt`` to zero in finite time when
    ``k2`` exceeds the bound ``C`` of ``|d delta/dt|`` (Levant's choice ``k1 = 1.5 sqrt(C)``,
    ``k2 = 1.1 C``), and then ``e`` decays as ``exp(-lam t)``. Sampled: ``w(k+1) = w(k) + dt
    k2 sgn(s(k))``, ``w = 0`` at :meth:`reset`; ``s`` is logged as the sliding variable.

    Defaults (:data:`~tdcontrol.controllers.gains.BASELINE_DEFAULTS`) at 1 ms: ``lam = omega =
    10`` [1/s] (the surface's pole at the bandwidth of TDC's defaults), ``k1 = 1.5 sqrt(C) =
    2.12`` [rad^(1/2)/s^(3/2)] and ``k2 = 1.1 C = 2.2`` [rad/s^3] with ``C = 2 rad/s^3``
    (measured on the paper's case 1: see ``docs/baselines.md``); at other sample periods they
    follow :func:`~tdcontrol.controllers.gains_for_dt` (``lam ~ 1/T_s``,
    ``k1 ~ T_s^(-3/2)``, ``k2 ~ T_s^-3``).

    Args:
        n: number of joints.
        lam: surface slope [1/s], > 0, scalar or per joint.
        k1: the square-root gain [rad^(1/2)/s^(3/2)], >= 0, scalar or per joint.
        k2: the integral gain [rad/s^3], >= 0, scalar or per joint.
        M_bar, L, dt, accel_cutoff, tau_max, on_bad_measurement: as for
            :class:`~tdcontrol.controllers.TDC`.
        continuous_joints, velocity, velocity_options, filtered_tde: as for
            :class:`~tdcontrol.controllers.TDC`.
    """

    name = "tde-sta"
    law = K.LAW_TDE_STA
    law_gains = ("lam", "k1", "k2")
    law_state_rows = 1  # the super-twisting integral w [rad/s^2]

    def __init__(self, n: int = 2, *, lam=None, k1=None, k2=None, M_bar=0.05, L=None, dt=1e-3,
                 accel_cutoff=None, tau_max=None, on_bad_measurement="raise",
                 continuous_joints=None, velocity="difference", velocity_options=None,
                 filtered_tde=False):
        own = type(self).__name__
        n = v.check_joints(own, n)
        rows = _set_gains(self, n, dt, {"lam": (lam, K.G_LAM), "k1": (k1, K.G_K1),
                                        "k2": (k2, K.G_K2)}, positive=("lam",))
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, continuous_joints=continuous_joints,
                    velocity=velocity, velocity_options=velocity_options,
                    filtered_tde=filtered_tde, rows=rows)

    @property
    def w(self) -> np.ndarray:
        """The super-twisting integral ``w`` [rad/s^2] for the next sample, shape (n,)."""
        return self.state[K.ROW_HIST + 2 * self.delay_samples]

    def params(self) -> dict:
        return {"lam": self.lam.tolist(), "k1": self.k1.tolist(), "k2": self.k2.tolist(),
                **_tde_params(self)}
