"""The paper's proposal: TDC with adaptive NTSM, eqs. (7)-(11) and (39)."""

from __future__ import annotations

import numpy as np

from .. import _validate as v
from ..errors import ParameterError
from . import kernels as K
from .base import _tde_params, default_gains
from .cntsm import CNTSM

__all__ = ["ANTSM", "SWITCHING", "adaptive_gains"]

SWITCHING = ("sat", "sign")


def adaptive_gains(own: str, n: int, eta, Delta, K_min, K_max, K0, adaptive,
                   switching) -> dict:
    """Validated gains of the adaptive switching term, eqs. (10), (11) and (39):
    ``eta, Delta, K_min, K_max, K0`` (``K0`` defaults to ``K_min``), ``adaptive``,
    ``switching``."""
    g = {"eta": v.check_per_joint(own, "eta", eta, n, lo=0.0, lo_open=True),
         "Delta": v.check_per_joint(own, "Delta", Delta, n, lo=0.0),
         "K_min": v.check_per_joint(own, "K_min", K_min, n, lo=0.0, lo_open=True),
         "K_max": v.check_per_joint(own, "K_max", K_max, n, lo=0.0, lo_open=True)}
    if np.any(g["K_min"] > g["K_max"]):
        raise ParameterError(
            f"{own}.K_min must be <= K_max, got K_min = {v.fmt(K_min)}, "
            f"K_max = {v.fmt(K_max)}", owner=own, name="K_min", value=K_min)
    if K0 is None:
        g["K0"] = g["K_min"]
    else:
        g["K0"] = v.check_per_joint(own, "K0", K0, n)
        if np.any(g["K0"] < g["K_min"]) or np.any(g["K0"] > g["K_max"]):
            raise ParameterError(
                f"{own}.K0 must be in [K_min, K_max] = [{v.fmt(K_min)}, {v.fmt(K_max)}], "
                f"got {v.fmt(K0)}", owner=own, name="K0", value=K0)
    g["adaptive"] = v.check_bool(own, "adaptive", adaptive)
    g["switching"] = v.check_choice(own, "switching", switching, SWITCHING)
    return g


class ANTSM(CNTSM):
    """TDC with adaptive nonsingular terminal sliding mode.

    ``switching="sat"`` (default, the form of the paper's simulations), eq. (39):

    .. math::
        \\tau = \\bar M\\Big(\\ddot q_d + \\tfrac{1}{a k}\\mathrm{sig}(\\dot e)^{2-a}
                + \\rho_1 s
                + \\rho_2\\,\\mathrm{sat}\\big(\\mathrm{sig}(s)^\\beta/\\varphi^\\beta\\big)
                + \\hat K\\,\\mathrm{sat}(s/\\varphi)\\Big) + \\hat h

    ``switching="sign"``, eq. (11): ``rho2 sig(s)^beta + K_hat sgn(s)`` in the bracket instead.

    Adaptive law, eq. (10), per joint, forward Euler with a clamp:
    ``K_hat <- clip(K_hat + dt eta sgn(|s| - Delta), K_min, K_max)``, ``K_hat(0) = K0``.

    Args:
        n: number of joints.
        k, a, phi, rho1, rho2, beta: as for :class:`CNTSM`.
        eta: adaptation rate [rad/s^3] (``K_hat`` is an acceleration [rad/s^2]), > 0.
        Delta: dead zone of the adaptation on ``|s|``, >= 0.
        K_min, K_max: bounds of ``K_hat``, 0 < K_min <= K_max.
        K0: initial ``K_hat``, in [K_min, K_max]; default K_min (the paper's choice).
        adaptive: False freezes ``K_hat`` at ``K0`` (steps 4-5 of the paper's Remark 1).
        switching: ``"sat"`` (eq. 39) or ``"sign"`` (eq. 11).
        M_bar, L, dt, accel_cutoff, tau_max, on_bad_measurement: as for :class:`TDC`.
        continuous_joints, velocity, velocity_options, filtered_tde: as for :class:`TDC`.

    Defaults (gains left at None) are the paper's section 4.2 values at ``dt = 1 ms``, moved to
    other sample periods by :func:`~tdcontrol.controllers.gains_for_dt`.
    """

    name = "antsm"
    law = K.LAW_ANTSM
    law_gains = ("k", "a", "rho1", "rho2", "beta", "eta", "Delta", "K_min", "K_max", "phi",
                 "switching")

    def __init__(self, n: int = 2, *, k=None, a=None, rho1=None, rho2=None, beta=None, eta=None,
                 Delta=None, K_min=None, K_max=None, K0=None, adaptive=True, phi=None,
                 switching="sat", M_bar=0.05, L=None, dt=1e-3, accel_cutoff=None, tau_max=None,
                 on_bad_measurement="raise", continuous_joints=None, velocity="difference",
                 velocity_options=None, filtered_tde=False):
        own = type(self).__name__
        n = v.check_joints(own, n)
        k, a, rho1, rho2, beta, phi, eta, Delta, K_min, K_max = default_gains(
            own, dt, k=k, a=a, rho1=rho1, rho2=rho2, beta=beta, phi=phi, eta=eta,
            Delta=Delta, K_min=K_min, K_max=K_max).values()
        self._init_sliding(own, n, k, a, phi, rho1, rho2, beta)
        for key, val in adaptive_gains(own, n, eta, Delta, K_min, K_max, K0, adaptive,
                                       switching).items():
            setattr(self, key, val)
        rows = self._sliding_rows()
        rows.update({K.G_ETA: self.eta if self.adaptive else np.zeros(n),
                     K.G_DELTA: self.Delta, K.G_KMIN: self.K_min, K.G_KMAX: self.K_max,
                     K.G_K0: self.K0})
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, continuous_joints=continuous_joints,
                    velocity=velocity, velocity_options=velocity_options,
                    filtered_tde=filtered_tde,
                    switching=K.SWITCH_SIGN if self.switching == "sign" else K.SWITCH_SAT,
                    rows=rows)

    def params(self) -> dict:
        return {**self._sliding_params(), "eta": self.eta.tolist(), "Delta": self.Delta.tolist(),
                "K_min": self.K_min.tolist(), "K_max": self.K_max.tolist(),
                "K0": self.K0.tolist(), "adaptive": self.adaptive, "switching": self.switching,
                **_tde_params(self)}
