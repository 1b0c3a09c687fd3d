"""TDC with nonsingular terminal sliding mode and a boundary-layer reaching term, eq. (38)."""

from __future__ import annotations

from .. import _validate as v
from . import kernels as K
from .base import Controller, _tde_params, default_gains

__all__ = ["NTSM"]


def surface_gains(own: str, n: int, k, a, phi) -> dict:
    """Validated gains of the NTSM surface, eq. (7), and the boundary layer ``phi``."""
    return {
        "k": v.check_per_joint(own, "k", k, n, lo=0.0, lo_open=True),
        "a": v.check_per_joint(own, "a", a, n, lo=1.0, hi=2.0, lo_open=True, hi_open=True),
        "phi": v.check_per_joint(own, "phi", phi, n, lo=0.0, lo_open=True),
    }


class NTSM(Controller):
    """The paper's Controller 3, eq. (38):

    .. math::
        s = e + k\\,\\mathrm{sig}(\\dot e)^a,\\qquad
        \\tau = \\bar M\\Big(\\ddot q_d + \\tfrac{1}{a k}\\mathrm{sig}(\\dot e)^{2-a}
                + \\rho_2\\,\\mathrm{sat}(s/\\varphi)\\Big) + \\hat h

    Args:
        n: number of joints.
        k: surface gain [s^a / rad^(a-1)], > 0. a: surface exponent, 1 < a < 2.
        rho2: reaching gain [rad/s^2], > 0. phi: boundary layer [rad], > 0.
        M_bar, L, dt, accel_cutoff, tau_max, on_bad_measurement: as for :class:`TDC`.
        continuous_joints, velocity, velocity_options, filtered_tde: as for :class:`TDC`.

    Defaults (gains left at None) are the paper's section 4.2 values at ``dt = 1 ms``, moved to
    other sample periods by :func:`~tdcontrol.controllers.gains_for_dt`.
    """

    name = "ntsm"
    law = K.LAW_NTSM
    law_gains = ("k", "a", "rho2", "phi")

    def __init__(self, n: int = 2, *, k=None, a=None, rho2=None, phi=None, M_bar=0.05, L=None,
                 dt=1e-3, accel_cutoff=None, tau_max=None, on_bad_measurement="raise",
                 continuous_joints=None, velocity="difference", velocity_options=None,
                 filtered_tde=False):
        own = type(self).__name__
        n = v.check_joints(own, n)
        k, a, rho2, phi = default_gains(own, dt, k=k, a=a, rho2=rho2, phi=phi).values()
        g = surface_gains(own, n, k, a, phi)
        self.k, self.a, self.phi = g["k"], g["a"], g["phi"]
        self.rho2 = v.check_per_joint(own, "rho2", rho2, n, lo=0.0, lo_open=True)
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, continuous_joints=continuous_joints,
                    velocity=velocity, velocity_options=velocity_options,
                    filtered_tde=filtered_tde,
                    rows={K.G_K: self.k, K.G_A: self.a, K.G_PHI: self.phi, K.G_RHO2: self.rho2})

    def params(self) -> dict:
        return {"k": self.k.tolist(), "a": self.a.tolist(), "rho2": self.rho2.tolist(),
                "phi": self.phi.tolist(), **_tde_params(self)}
