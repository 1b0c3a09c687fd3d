"""The control laws of the TDC family, each defined once.

Every law of the paper is written here and nowhere else: its sliding surface, its reaching law
(the bracket ``v`` of ``tau = M_bar v + h_hat``), its adaptation and its torque limit, as small
compiled functions of scalars. The places that run a law call these functions (each is
compiled once and LLVM inlines it into its callers, ``forceinline``, so a call costs nothing):

* the scalar kernel :func:`tdcontrol.controllers.kernels.controller_step` (``Controller.step``,
  the fused simulation loop, the batches, the MuJoCo loop), one joint at a time;
* the SIMD lanes of :mod:`tdcontrol.simulation._lanes`, one lane (one run) at a time;
* the task-space forms (:func:`task_bracket`), one task coordinate at a time.

The C export (:mod:`tdcontrol.deploy.export_c`) writes the same operations as C text, in the
same order; its tests hold it to :func:`~tdcontrol.controllers.kernels.controller_step` bit for
bit for every law of :data:`LAWS` it exports, and it refuses the laws it does not know.

The laws, with ``e = q_d - q``, ``de = dq_d - dq``, ``sig(x)^p = |x|^p sgn(x)``:

* eq. (7), the NTSM surface: ``s = e + k sig(de)^a``, with ``1 < a < 2``;
* eq. (6), TDC: ``v = ddq_d + kp e + kd de``;
* eq. (38), NTSM ("Controller 3"): ``v = ddq_d + N + rho2 sat(s / phi)``;
* eq. (37), CNTSM ("Controller 2"):
  ``v = ddq_d + N + rho1 s + rho2 sat(sig(s)^beta / phi^beta)``;
* eq. (39), ANTSM (the proposal): eq. (37) ``+ K_hat sat(s / phi)``; eq. (11) is its
  discontinuous form ``v = ddq_d + N + rho1 s + rho2 sig(s)^beta + K_hat sgn(s)``;
* eq. (10), the adaptive gain: ``K_hat <- clamp(K_hat + dt eta sgn(|s| - Delta), K_min, K_max)``;

where ``N = sig(de)^(2 - a) / (a k)`` is the NTSM error-dynamics term. The computed-torque
baseline (not TDC) uses the bracket of eq. (6) as its outer loop.

The comparison baselines of the literature (``docs/baselines.md``), each written once below:

* PID (model-free, no TDE): ``tau = Kp e + Ki z + Kd de``, ``z(k) = z(k-1) + dt e(k)``;
* PD plus gravity compensation (Takegaki and Arimoto 1981; model-based):
  ``tau = Kp e + Kd de + G_hat(q)``;
* PD plus the nonlinear disturbance observer of Chen et al. (2000; model-based): computed
  torque's ``v`` of eq. (6), ``tau = M_hat(q) v + b_hat - d_hat``, ``d_hat = z + X^-1 dq``,
  ``z <- z + dt X^-1 M_hat(q)^-1 (b_hat - tau - d_hat)``;
* TDE with a super-twisting reaching law (Kali et al. 2018): ``s = de + lam e``,
  ``v = ddq_d + lam de + k1 sig(s)^(1/2) + w``, ``w <- w + dt k2 sgn(s)``.

They keep their state (the integral, the observer, ``w``) in the rows of the kernel's state
after the histories, where a user law keeps its own.

Each function takes the powers ``|x|^p`` it needs as arguments where a caller may want to
compute them apart (the lanes evaluate ``pow`` in loops of their own so that the arithmetic
around it vectorises); the operations, and so the bits, are the same in every caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import cfunc, config, njit, types
from numba.extending import intrinsic

__all__ = ["LAWS", "LawSpec", "law_spec", "LAW_TDC", "LAW_NTSM", "LAW_CNTSM", "LAW_ANTSM",
           "LAW_COMPUTED_TORQUE", "LAW_USER", "LAW_PID", "LAW_PD_GRAVITY", "LAW_PD_NDOB",
           "LAW_TDE_STA", "SWITCH_SAT", "SWITCH_SIGN", "law_function",
           "USER_LAW_SIGNATURE", "is_sliding", "sgn", "sig", "sig_pow", "sat",
           "clamp", "surface", "ntsm_term", "bracket", "phi_power_beta", "adapt", "task_bracket",
           "has_tde", "is_model_based", "integrate", "pid_torque", "pd_torque", "sta_surface",
           "sta_bracket", "sta_update", "ndob_estimate", "ndob_update"]

# Law codes (``icfg[0]`` of the kernel).
LAW_TDC = 0  # eq. (6)
LAW_NTSM = 1  # eq. (38), "Controller 3"
LAW_CNTSM = 2  # eq. (37), "Controller 2"
LAW_ANTSM = 3  # eq. (39) / (11), the paper's proposal
LAW_COMPUTED_TORQUE = 4  # model-based baseline (not TDC; fed the model's M and bias)
LAW_USER = 5  # a law written outside the package (:func:`law_function`)
# The comparison baselines (not in the paper's study; docs/baselines.md).
LAW_PID = 6  # model-free, no TDE: the bracket is the torque
LAW_PD_GRAVITY = 7  # model-based: PD + the model's gravity (Takegaki and Arimoto 1981)
LAW_PD_NDOB = 8  # model-based: computed torque - the NDOB's estimate (Chen et al. 2000)
LAW_TDE_STA = 9  # TDE + super-twisting reaching law (Kali et al. 2018)

# Switching term of ANTSM (``icfg[1]``).
SWITCH_SAT = 0  # eq. (39): boundary layer phi
SWITCH_SIGN = 1  # eq. (11): discontinuous

# The gains of the laws, one row each of the kernel's ``gains`` array (shape (NG, n)).
G_K, G_A, G_RHO1, G_RHO2, G_BETA, G_ETA, G_DELTA = 0, 1, 2, 3, 4, 5, 6
G_KMIN, G_KMAX, G_PHI, G_KP, G_KD, G_K0, G_TAU_MAX = 7, 8, 9, 10, 11, 12, 13
G_WRAP = 14  # 1 for a continuous joint: errors and differences wrap to (-pi, pi]
# Free rows for the gains of laws outside the paper (a user law names its own).
G_P0, G_P1, G_P2, G_P3 = 15, 16, 17, 18
# The velocity estimator's gains (``velocity=``, :mod:`.estimators`): Levant's differentiator's
# ``lambda_i L^(1/(3-i))`` or the Kalman filter's steady-state gain, per joint.
G_V0, G_V1, G_V2 = 19, 20, 21
NG = 22
# The comparison baselines' own gains, in the free rows (a controller runs one law, so laws
# may share a row): PID's and PD-gravity's Kp and Kd are the rows G_KP and G_KD.
G_KI = G_P0  # PID's integral gain [N m/(rad s)]
G_XINV = G_P0  # the NDOB's X^-1 [N m s/rad], per joint (a diagonal X)
G_LAM = G_P0  # tde-sta's surface slope [1/s]
G_K1 = G_P1  # tde-sta's k1 [rad^(1/2)/s^(3/2)]
G_K2 = G_P2  # tde-sta's k2 [rad/s^3]


@dataclass(frozen=True)
class LawSpec:
    """What a law is: its code, names, equations and the gains it reads.

    Attributes:
        code: the kernel's law code (``LAW_*``).
        name: the law's short name, as the joint-space controller's registry name.
        title: one line for reports, the C export's header and the docs.
        equations: the paper's equation numbers the law implements.
        gains: the paper names of the gains its bracket and adaptation read, in the order the
            C export lists them.
        sliding: whether it has the sliding variable ``s`` of eq. (7) (else ``s`` is NaN).
        adaptive: whether it adapts ``K_hat`` by eq. (10) (else ``K_hat`` is NaN).
        model_based: whether it reads a model of the plant (the baselines), not the TDE.
        tde: whether the kernel adds the TDE of eq. (4), ``tau = M_bar v + h_hat`` (else
            ``h_hat`` is NaN and ``M_bar`` is not read).
        robust: whether it has a robust (switching) term that covers the TDE error, so that
            its default gains keep the rate rule whatever the TDE's bandwidth
            (:func:`~tdcontrol.controllers.gains_for_dt`).
        reference: where a law from outside the paper comes from.
    """

    code: int
    name: str
    title: str
    equations: tuple[str, ...]
    gains: tuple[str, ...]
    sliding: bool
    adaptive: bool
    model_based: bool = False
    tde: bool = True
    robust: bool = False
    reference: str = ""


_SURFACE = ("k", "a", "phi")
_ADAPTATION = ("eta", "Delta", "K_min", "K_max", "K0")

#: The laws by code.
LAWS = {
    LAW_TDC: LawSpec(LAW_TDC, "tdc", "TDC with linear error dynamics, eq. (6)", ("6",),
                     ("kp", "kd"), sliding=False, adaptive=False),
    LAW_NTSM: LawSpec(LAW_NTSM, "ntsm",
                      "TDC with NTSM and a boundary-layer reaching term, eq. (38)",
                      ("7", "38"), (*_SURFACE, "rho2"), sliding=True, adaptive=False,
                      robust=True),
    LAW_CNTSM: LawSpec(LAW_CNTSM, "cntsm",
                       "TDC with continuous NTSM and a fast-TSM-type reaching law, eq. (37)",
                       ("7", "37"), (*_SURFACE, "rho1", "beta", "rho2"), sliding=True,
                       adaptive=False, robust=True),
    LAW_ANTSM: LawSpec(LAW_ANTSM, "antsm",
                       "TDC with adaptive NTSM, eqs. (7)-(10) and (39) (switching sat(s / phi))",
                       ("7", "10", "39", "11"), (*_SURFACE, "rho1", "beta", "rho2", *_ADAPTATION),
                       sliding=True, adaptive=True, robust=True),
    LAW_COMPUTED_TORQUE: LawSpec(LAW_COMPUTED_TORQUE, "computed-torque",
                                 "computed torque on a nominal model (baseline)", ("6",),
                                 ("kp", "kd"), sliding=False, adaptive=False, model_based=True,
                                 tde=False),
    LAW_PID: LawSpec(LAW_PID, "pid", "PID on the joint errors, no TDE (baseline)", (),
                     ("Kp", "Ki", "Kd"), sliding=False, adaptive=False, tde=False,
                     reference="textbook PID, torque gains"),
    LAW_PD_GRAVITY: LawSpec(LAW_PD_GRAVITY, "pd-gravity",
                            "PD plus the nominal model's gravity (baseline)", (), ("Kp", "Kd"),
                            sliding=False, adaptive=False, model_based=True, tde=False,
                            reference="Takegaki and Arimoto 1981, ASME J. Dyn. Syst. Meas. "
                                      "Control 103(2)"),
    LAW_PD_NDOB: LawSpec(LAW_PD_NDOB, "pd-ndob",
                         "computed torque with a nonlinear disturbance observer (baseline)",
                         ("6",), ("kp", "kd", "X_inv"), sliding=False, adaptive=False,
                         model_based=True, tde=False,
                         reference="Chen, Ballance, Gawthrop and O'Reilly 2000, IEEE Trans. "
                                   "Ind. Electron. 47(4)"),
    LAW_TDE_STA: LawSpec(LAW_TDE_STA, "tde-sta",
                         "TDE with a super-twisting reaching law on a linear surface (baseline)",
                         ("4",), ("lam", "k1", "k2"), sliding=False, adaptive=False,
                         robust=True,
                         reference="Kali, Saad, Benjelloun and Khairallah 2018, Nonlinear "
                                   "Dynamics 93"),
}

#: The title of ANTSM with the discontinuous switching of eq. (11).
ANTSM_SIGN_TITLE = "TDC with adaptive NTSM, eqs. (7)-(11) (switching sgn(s))"


def law_spec(code: int) -> LawSpec:
    """The :class:`LawSpec` of law ``code``; KeyError for a code no law has."""
    return LAWS[int(code)]


# -- the functions of eq. (8) and the boundary layer ------------------------------------------
# Selects rather than branches, so that a loop over lanes or joints that calls them has no
# branch to stop vectorisation; NaN goes through each as it does through the comparisons.


@njit(cache=True, forceinline=True)
def sgn(x):
    """Sign function of eq. (8): 1, 0 or -1 (``sgn(0) = 0``; NaN gives 0)."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True, forceinline=True)
def sig_pow(x, x_pow):
    """``sig(x)^p = |x|^p sgn(x)`` given ``x_pow = |x|^p`` (0 at ``x = 0``)."""
    return 0.0 if x == 0.0 else x_pow * sgn(x)


@njit(cache=True, forceinline=True)
def sig(x, p):
    """``sig(x)^p = |x|^p sgn(x)`` (docs/reproduction.md, item 2), element of eq. (7)."""
    return 0.0 if x == 0.0 else abs(x) ** p * sgn(x)


@njit(cache=True, forceinline=True)
def sat(x):
    """Saturation: ``x`` clipped to ``[-1, 1]`` (NaN stays NaN)."""
    y = 1.0 if x > 1.0 else x
    return -1.0 if x < -1.0 else y


@njit(cache=True, forceinline=True)
def clamp(tau, lim):
    """The actuator limit: ``tau`` [N m] clipped to ``[-lim, lim]`` (``lim = inf``: none).
    The TDE must see the torque actually applied, or it winds up."""
    return lim if tau > lim else (-lim if tau < -lim else tau)


# -- the laws ---------------------------------------------------------------------------------


@njit(cache=True, forceinline=True)
def surface(e, k, sig_de_a):
    """Eq. (7): the NTSM sliding variable ``s = e + k sig(de)^a``, given ``sig(de)^a``."""
    return e + k * sig_de_a


@njit(cache=True, forceinline=True)
def ntsm_term(sig_de_2ma, a_k):
    """``N = sig(de)^(2 - a) / (a k)``, the NTSM error-dynamics term of eqs. (11), (37)-(39),
    given ``sig(de)^(2 - a)`` and ``a k``."""
    return sig_de_2ma / a_k


@njit(cache=True, forceinline=True)
def bracket(law, sign_switch, ddq_d, e, de, s, N, sig_s_beta, K_hat, kp, kd, rho1, rho2, phi,
            phi_beta):
    """The bracket ``v`` [rad/s^2] of ``tau = M_bar v + h_hat`` for one joint.

    Args:
        law: ``LAW_*``; sign_switch: ANTSM with the ``sgn`` switching of eq. (11).
        ddq_d: reference acceleration; e, de: the errors ``q_d - q``, ``dq_d - dq``.
        s: eq. (7) (sliding laws); N: :func:`ntsm_term`; sig_s_beta: ``sig(s)^beta``
            (CNTSM, ANTSM); K_hat: the adaptive gain of this sample (ANTSM).
        kp, kd: eq. (6); rho1, rho2, phi, phi_beta: the reaching gains, the boundary layer
            and ``phi^beta``.
    """
    if law == LAW_TDC or law == LAW_COMPUTED_TORQUE:
        # eq. (6): linear error dynamics (also the outer loop of computed torque).
        return ddq_d + kp * e + kd * de
    if law == LAW_NTSM:
        return ddq_d + N + rho2 * sat(s / phi)  # eq. (38)
    if law == LAW_ANTSM and sign_switch:
        return ddq_d + N + rho1 * s + rho2 * sig_s_beta + K_hat * sgn(s)  # eq. (11)
    # eq. (37); eq. (39) adds the adaptive switching term
    v = ddq_d + N + rho1 * s + rho2 * sat(sig_s_beta / phi_beta)
    if law == LAW_ANTSM:
        v += K_hat * sat(s / phi)
    return v


@njit(cache=True, forceinline=True)
def phi_power_beta(law, sign_switch, phi, beta):
    """``phi^beta``, the scale of eqs. (37) and (39)'s reaching term, where the law reads it
    (1.0 elsewhere: the other laws skip the ``pow``)."""
    if law == LAW_CNTSM or (law == LAW_ANTSM and not sign_switch):
        return phi ** beta
    return 1.0


@njit(cache=True, forceinline=True)
def adapt(K_hat, s, dt_eta, delta, k_min, k_max):
    """Eq. (10), forward Euler with the clamp to ``[K_min, K_max]``: the gain of the next
    sample, given ``dt eta`` (the product of the sample period [s] and the rate)."""
    K_next = K_hat + dt_eta * sgn(abs(s) - delta)
    return min(max(K_next, k_min), k_max)


@njit(cache=True)
def task_bracket(law, sign_switch, dt, gains, e, de, ddx_d, K_hat, v_out, s_out, K_next):
    """The laws on a task error, one task coordinate at a time (the task-space forms).

    Args:
        law, sign_switch: as :func:`bracket`; dt: the sample period [s] (eq. 10).
        gains: the gain rows ``G_*``, shape (NG, m), one column per task coordinate.
        e, de, ddx_d: task error, its rate and the reference acceleration, shape (m,).
        K_hat: the adaptive gain of this sample, shape (m,) (read by ANTSM only).
        v_out: out, the task acceleration ``ddx*``; s_out: out, eq. (7) (NaN for TDC);
        K_next: out, eq. (10)'s gain for the next sample (written for ANTSM only).
    """
    sliding = law != LAW_TDC and law != LAW_COMPUTED_TORQUE
    for i in range(e.shape[0]):
        k = gains[G_K, i]
        a = gains[G_A, i]
        phi = gains[G_PHI, i]
        beta = gains[G_BETA, i]
        s = np.nan
        N = 0.0
        sig_s_beta = 0.0
        if sliding:
            s = surface(e[i], k, sig(de[i], a))
            N = ntsm_term(sig(de[i], 2.0 - a), a * k)
            if law != LAW_NTSM:
                sig_s_beta = sig(s, beta)
        v_out[i] = bracket(law, sign_switch, ddx_d[i], e[i], de[i], s, N, sig_s_beta, K_hat[i],
                           gains[G_KP, i], gains[G_KD, i], gains[G_RHO1, i],
                           gains[G_RHO2, i], phi, phi_power_beta(law, sign_switch, phi, beta))
        s_out[i] = s
        if law == LAW_ANTSM:
            K_next[i] = adapt(K_hat[i], s, dt * gains[G_ETA, i], gains[G_DELTA, i],
                              gains[G_KMIN, i], gains[G_KMAX, i])


@njit(cache=True, forceinline=True)
def is_sliding(law):
    """Whether law ``law`` has the sliding variable ``s`` of eq. (7) (else ``s`` is NaN)."""
    return law == LAW_NTSM or law == LAW_CNTSM or law == LAW_ANTSM


@njit(cache=True, forceinline=True)
def is_model_based(law):
    """Whether law ``law`` reads the nominal model's terms ``M_model``, ``b_model``, which the
    callers evaluate before each sample."""
    return law == LAW_COMPUTED_TORQUE or law == LAW_PD_GRAVITY or law == LAW_PD_NDOB


@njit(cache=True, forceinline=True)
def has_tde(law):
    """Whether the kernel adds the TDE of eq. (4) to law ``law``'s bracket (else ``h_hat``
    is NaN and ``M_bar`` is not read)."""
    return not (is_model_based(law) or law == LAW_PID)


# -- the comparison baselines (docs/baselines.md) ------------------------------------------------
# Scalar functions of one joint, as the laws above; the kernel holds their state.


@njit(cache=True, forceinline=True)
def integrate(x, dt, rate):
    """One forward-Euler step ``x + dt rate`` (PID's integral of the error, tde-sta's ``w``,
    the NDOB's ``z``)."""
    return x + dt * rate


@njit(cache=True, forceinline=True)
def pid_torque(e, de, integral, kp, ki, kd):
    """PID: ``tau = Kp e + Ki z + Kd de`` [N m], with ``z`` the integral of ``e`` [rad s]
    (torque gains: [N m/rad], [N m/(rad s)], [N m s/rad])."""
    return kp * e + ki * integral + kd * de


@njit(cache=True, forceinline=True)
def pd_torque(e, de, kp, kd):
    """The PD part of PD plus gravity, ``Kp e + Kd de`` [N m]; the kernel adds ``G_hat(q)``."""
    return kp * e + kd * de


@njit(cache=True, forceinline=True)
def sta_surface(e, de, lam):
    """tde-sta's linear sliding surface ``s = de + lam e`` [rad/s]."""
    return de + lam * e


@njit(cache=True, forceinline=True)
def sta_bracket(ddq_d, de, s, w, lam, k1):
    """tde-sta's bracket ``v = ddq_d + lam de + k1 sig(s)^(1/2) + w`` [rad/s^2] (Kali et
    al. 2018), ``w`` the integral of ``k2 sgn(s)``."""
    return ddq_d + lam * de + k1 * (math.sqrt(abs(s)) * sgn(s)) + w


@njit(cache=True, forceinline=True)
def sta_update(w, dt, k2, s):
    """The super-twisting integral of the next sample, ``w + dt k2 sgn(s)`` [rad/s^2]."""
    return integrate(w, dt, k2 * sgn(s))


@njit(cache=True, forceinline=True)
def ndob_estimate(z, x_inv, dq):
    """The NDOB's estimate ``d_hat = z + p(dq)`` [N m] with ``p(dq) = X^-1 dq`` (Chen et
    al. 2000; ``X^-1`` diagonal, entry ``x_inv`` [N m s/rad])."""
    return z + x_inv * dq


@njit(cache=True, forceinline=True)
def ndob_update(z, dt, x_inv, m_inv_r):
    """The observer's state of the next sample, ``z + dt (L(q) r)_i`` with
    ``L(q) = X^-1 M_hat(q)^-1``, given ``m_inv_r = (M_hat(q)^-1 r)_i`` and
    ``r = b_hat - tau - d_hat`` (``dz/dt = -L z + L (C dq + G - tau - p(dq))``)."""
    return integrate(z, dt, x_inv * m_inv_r)


# -- laws written outside the package -----------------------------------------------------------

#: The C signature of a user law (:func:`law_function`):
#: ``v = law(ddq_d, e, de, dt, gains, state, i, n)``.
USER_LAW_SIGNATURE = types.float64(
    types.float64, types.float64, types.float64, types.float64,
    types.CPointer(types.float64), types.CPointer(types.float64), types.int64, types.int64)


def law_function(fn):
    """Compile ``fn`` as a law the kernels run: a bracket ``v`` [rad/s^2] for one joint.

    ``fn(ddq_d, e, de, dt, gains, state, i, n) -> v`` receives the reference acceleration, the
    errors ``e = q_d - q`` and ``de = dq_d - dq`` of joint ``i`` of ``n``, the sample period
    ``dt`` [s], and pointers to the controller's gains (``numba.carray(gains, (NG, n))``, rows
    ``G_*``) and to the law's own state (``numba.carray(state, (rows, n))``, the
    ``law_state_rows`` of its controller, zero at :meth:`~Controller.reset`, kept from sample to
    sample). The kernels add the TDE, ``tau = M_bar v + h_hat``, and the torque limit; see
    ``docs/extending.md``.

    The result is a numba ``cfunc``: the compiled loops call it through its address, so they
    are compiled (and cached) once for every law.
    """
    if config.DISABLE_JIT:
        from ..errors import ParameterError

        raise ParameterError("law_function needs numba's compiler (NUMBA_DISABLE_JIT is set)",
                             owner="law_function", name="fn", value=fn)
    try:
        return cfunc(USER_LAW_SIGNATURE, cache=True)(fn)
    except RuntimeError:  # no file to cache beside (a notebook, an exec'd string)
        return cfunc(USER_LAW_SIGNATURE)(fn)


@intrinsic
def _call_user_law(typingctx, address, ddq_d, e, de, dt, gains, state, state_offset, i, n):
    """Call the user law at ``address`` (a :func:`law_function`) with pointers to ``gains``
    and to element ``state_offset`` of ``state`` (both C-contiguous float64 arrays)."""
    from llvmlite import ir

    sig = types.float64(address, ddq_d, e, de, dt, gains, state, state_offset, i, n)

    def codegen(context, builder, signature, args):
        addr, a_ddq, a_e, a_de, a_dt, g_arr, s_arr, s_off, a_i, a_n = args
        g = context.make_array(signature.args[5])(context, builder, g_arr)
        st = context.make_array(signature.args[6])(context, builder, s_arr)
        dbl, i64 = ir.DoubleType(), ir.IntType(64)
        fnty = ir.FunctionType(dbl, [dbl, dbl, dbl, dbl, dbl.as_pointer(), dbl.as_pointer(),
                                     i64, i64])
        fptr = builder.inttoptr(addr, fnty.as_pointer())
        return builder.call(fptr, [a_ddq, a_e, a_de, a_dt, g.data,
                                   builder.gep(st.data, [s_off]), a_i, a_n])

    return sig, codegen


@njit(cache=True, inline="always")
def user_bracket(address, ddq_d, e, de, dt, gains, state, state_offset, i, n):
    """The bracket ``v`` of the user law at ``address`` for joint ``i`` (:func:`law_function`);
    its state starts at element ``state_offset`` of the kernel's ``state``."""
    return _call_user_law(address, ddq_d, e, de, dt, gains, state, state_offset, i, n)
