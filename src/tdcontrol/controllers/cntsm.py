"""TDC with continuous NTSM and a fast-TSM-type reaching law, eq. (37)."""

from __future__ import annotations

from .. import _validate as v
from . import kernels as K
from .base import Controller, _tde_params, default_gains
from .ntsm import surface_gains

__all__ = ["CNTSM"]


def reaching_gains(own: str, n: int, rho1, rho2, beta) -> dict:
    """Validated gains of the fast-TSM-type reaching law ``-rho1 s - rho2 sig(s)^beta``."""
    return {
        "rho1": v.check_per_joint(own, "rho1", rho1, n, lo=0.0, lo_open=True),
        "rho2": v.check_per_joint(own, "rho2", rho2, n, lo=0.0, lo_open=True),
        "beta": v.check_per_joint(own, "beta", beta, n, lo=0.0, hi=1.0, lo_open=True,
                                  hi_open=True),
    }


class CNTSM(Controller):
    """The paper's Controller 2, eq. (37):

    .. math::
        \\tau = \\bar M\\Big(\\ddot q_d + \\tfrac{1}{a k}\\mathrm{sig}(\\dot e)^{2-a}
                + \\rho_1 s
                + \\rho_2\\,\\mathrm{sat}\\big(\\mathrm{sig}(s)^\\beta/\\varphi^\\beta\\big)
                \\Big) + \\hat h

    Args:
        n: number of joints.
        k, a, phi: surface and boundary layer, as for :class:`NTSM`.
        rho1: linear reaching gain [1/s^2], > 0. rho2: power reaching gain, > 0.
        beta: reaching exponent, 0 < beta < 1.
        M_bar, L, dt, accel_cutoff, tau_max, on_bad_measurement: as for :class:`TDC`.
        continuous_joints, velocity, velocity_options, filtered_tde: as for :class:`TDC`.

    Defaults (gains left at None) are the paper's section 4.2 values at ``dt = 1 ms``, moved to
    other sample periods by :func:`~tdcontrol.controllers.gains_for_dt`.
    """

    name = "cntsm"
    law = K.LAW_CNTSM
    law_gains = ("k", "a", "rho1", "rho2", "beta", "phi")

    def __init__(self, n: int = 2, *, k=None, a=None, rho1=None, rho2=None, beta=None, phi=None,
                 M_bar=0.05, L=None, dt=1e-3, accel_cutoff=None, tau_max=None,
                 on_bad_measurement="raise", continuous_joints=None, velocity="difference",
                 velocity_options=None, filtered_tde=False):
        own = type(self).__name__
        n = v.check_joints(own, n)
        k, a, rho1, rho2, beta, phi = default_gains(own, dt, k=k, a=a, rho1=rho1,
                                                    rho2=rho2, beta=beta, phi=phi).values()
        self._init_sliding(own, n, k, a, phi, rho1, rho2, beta)
        self._setup(n, dt=dt, M_bar=M_bar, L=L, accel_cutoff=accel_cutoff, tau_max=tau_max,
                    on_bad_measurement=on_bad_measurement, continuous_joints=continuous_joints,
                    velocity=velocity, velocity_options=velocity_options,
                    filtered_tde=filtered_tde,
                    rows=self._sliding_rows())

    def _init_sliding(self, own, n, k, a, phi, rho1, rho2, beta):
        g = {**surface_gains(own, n, k, a, phi), **reaching_gains(own, n, rho1, rho2, beta)}
        self.k, self.a, self.phi = g["k"], g["a"], g["phi"]
        self.rho1, self.rho2, self.beta = g["rho1"], g["rho2"], g["beta"]

    def _sliding_rows(self) -> dict:
        return {K.G_K: self.k, K.G_A: self.a, K.G_PHI: self.phi, K.G_RHO1: self.rho1,
                K.G_RHO2: self.rho2, K.G_BETA: self.beta}

    def _sliding_params(self) -> dict:
        return {"k": self.k.tolist(), "a": self.a.tolist(), "rho1": self.rho1.tolist(),
                "rho2": self.rho2.tolist(), "beta": self.beta.tolist(), "phi": self.phi.tolist()}

    def params(self) -> dict:
        return {**self._sliding_params(), **_tde_params(self)}
