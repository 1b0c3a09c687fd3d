"""Classical time delay control with linear error dynamics, eq. (6)."""

from __future__ import annotations

from .. import _validate as v
from . import kernels as K
from .base import Controller, _tde_params, default_gains

__all__ = ["TDC"]


class TDC(Controller):
    """Classical TDC, eq. (6):

    .. math:: \\tau = \\bar M (\\ddot q_d + k_p e + k_d \\dot e) + \\hat h,\\qquad
              \\hat h = \\tau(t - L) - \\bar M \\ddot q(t - L)

    With an exact TDE the error obeys ``ddot e + kd dot e + kp e = 0``. The paper gives no gains
    for this baseline; the defaults place both poles at ``-omega`` with ``omega = 10 rad/s``
    (critically damped: ``kp = omega^2 = 100 s^-2``, ``kd = 2 omega = 20 s^-1``). That is about
    the bandwidth of the NTSM laws with the paper's ``k = 1, rho = 2`` near the surface, and
    two decades below the 1 kHz sample rate, so the TDE's one-sample lag stays negligible.
    At other sample periods a gain left at None follows :func:`~tdcontrol.controllers.gains_for_dt`
    (``omega = 10 / T_s`` rad/s with ``T_s = max(1, dt / 10 ms)``).

    Args:
        n: number of joints.
        kp: position gain [1/s^2], > 0, scalar or per joint; default ``omega^2``.
        kd: velocity gain [1/s], > 0, scalar or per joint; default ``2 omega``.
        M_bar: the constant inertia estimate [kg m^2]: scalar, per joint, or SPD (n, n).
        L: TDE delay [s] (seconds, not samples): a whole number of sample periods from 1 to
            ``MAX_DELAY_SAMPLES`` = 10; default one sample, ``L = dt``.
        dt: sample period [s].
        accel_cutoff: cut-off [Hz] of a first-order low-pass filter on the estimated
            acceleration, or None (no filter, the paper's setting).
        tau_max: per-joint torque limit [N m] or None; the TDE uses the limited torque.
        on_bad_measurement: ``"raise"`` (MeasurementError) or ``"hold"`` (repeat the last torque).
        continuous_joints: None, a bool, or one bool per joint: continuous (unlimited) joints
            whose position is reported wrapped (e.g. in ``[-pi, pi)``); their error ``q_d - q``
            and the backward difference ``q(k) - q(k-1)`` wrap to ``(-pi, pi]``, so a jump of
            2 pi in the reading is no motion.
        velocity: the velocity and acceleration estimator (``docs/estimators.md``):
            ``"difference"`` (default, the backward differences above), ``"levant"``
            (Levant's robust exact differentiator) or ``"kalman"`` (a steady-state Kalman
            filter on a constant-acceleration model); its velocity feeds the law, its
            acceleration the TDE. Not among :func:`~tdcontrol.controllers.parameters`.
        velocity_options: the estimator's options (None: the defaults of
            :data:`~tdcontrol.controllers.estimators.DEFAULT_OPTIONS`): ``{"L": rad/s^3,
            "substeps": int}`` for Levant, ``{"jerk_psd": rad^2/s^5, "noise_std": rad}`` for
            Kalman.
        filtered_tde: the filtered TDE, ``h_hat = F[tau](k-L) - M_bar F[ddq](k-L)``: the
            torque of eq. (4) low-passed by the filter of the acceleration (needs
            ``accel_cutoff``).
    """

    name = "tdc"
    law = K.LAW_TDC
    law_gains = ("kp", "kd")

    def __init__(self, n: int = 2, *, kp=None, kd=None, M_bar=0.05, L=None, dt=1e-3,
                 accel_cutoff=None, tau_max=None, on_bad_measurement="raise",
                 continuous_joints=None, velocity="difference", velocity_options=None,
                 filtered_tde=False):
        own = type(self).__name__
        n = v.check_joints(own, n)
        kp, kd = default_gains(own, dt, kp=kp, kd=kd).values()
        self.kp = v.check_per_joint(own, "kp", kp, n, lo=0.0, lo_open=True)
        self.kd = v.check_per_joint(own, "kd", kd, n, lo=0.0, lo_open=True)
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, continuous_joints=continuous_joints,
                    velocity=velocity, velocity_options=velocity_options,
                    filtered_tde=filtered_tde,
                    rows={K.G_KP: self.kp, K.G_KD: self.kd})

    def params(self) -> dict:
        return {"kp": self.kp.tolist(), "kd": self.kd.tolist(), **_tde_params(self)}
