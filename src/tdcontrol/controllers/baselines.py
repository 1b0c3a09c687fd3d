"""Model-based baselines: the controllers a user would otherwise pick when a model exists."""

from __future__ import annotations

import numpy as np

from .. import _validate as v
from ..errors import ParameterTypeError
from . import kernels as K
from .base import Controller, default_gains

__all__ = ["ComputedTorque"]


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


class ComputedTorque(Controller):
    """Computed-torque (inverse dynamics) control with a PD outer loop:

    .. math:: \\tau = \\hat M(q) (\\ddot q_d + k_p e + k_d \\dot e) + \\hat C(q, \\dot q)\\dot q
              + \\hat G(q) + \\hat F_r(\\dot q)

    The friction feed-forward is evaluated at the reference velocity, ``Fr(dq_d)``, the usual
    practice: the sign of a differenced velocity flips at random near rest, and a Coulomb
    feed-forward that flips with it holds the joint stuck under zero-order hold.

    The only controller that is handed a model, explicitly, as ``model``: any object with
    ``n``, ``mass_matrix(q)``, ``bias(q, dq)`` and ``friction(dq)`` (a plant instance built with
    the *nominal* parameters, so that model error is visible). With an exact model the error
    obeys ``ddot e + kd dot e + kp e = 0`` up to the disturbance and sampling.

    Args:
        model: the nominal model.
        kp: [1/s^2], kd: [1/s], > 0; defaults as for :class:`TDC` (poles at -10 rad/s at 1 ms).
        include_friction: add the model's friction to the feed-forward.
        dt: sample period [s].
        tau_max, on_bad_measurement: as for :class:`TDC`.
    """

    name = "computed-torque"
    law = K.LAW_COMPUTED_TORQUE
    law_gains = ("kp", "kd", "include_friction")
    model_based = True

    def __init__(self, model, *, kp=None, kd=None, include_friction=True, dt=1e-3,
                 tau_max=None, on_bad_measurement="raise"):
        own = type(self).__name__
        self.model = check_model(own, model)
        n = v.check_int(own, "n", model.n, lo=1)
        kp, kd = default_gains(own, dt, kp=kp, kd=kd).values()
        self.kp = v.check_per_joint(own, "kp", kp, n, lo=0.0, lo_open=True)
        self.kd = v.check_per_joint(own, "kd", kd, n, lo=0.0, lo_open=True)
        self.include_friction = v.check_bool(own, "include_friction", include_friction)
        # No TDE: M_bar and L are placeholders the shared kernel never reads for this law.
        self._setup(n, dt=dt, M_bar=1.0, L=dt, accel_cutoff=None, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement,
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
                "on_bad_measurement": self.on_bad_measurement}
