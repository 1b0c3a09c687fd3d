"""Plant effects: friction models, encoder quantisation, actuator lag and torque ripple.

A :class:`PlantEffects` is handed to :func:`~tdcontrol.simulate` and
:func:`~tdcontrol.simulate_batch` (``effects=``) and changes the plant of eq. (1) that the
controller drives, without changing the plant object:

.. math::
    M(q) \\ddot q + C(q, \\dot q) \\dot q + G(q) + F_r(\\dot q) + \\tau_d
        = \\tau_m - F_S(\\dot q) - F_L(\\dot q, z)

* ``stribeck`` (:class:`Stribeck`): ``F_S = (F_c + (F_s - F_c) exp(-|dq / v_s|^delta))
  sgn(dq) + F_v dq``, added to the plant's own friction ``F_r``.
* ``lugre`` (:class:`LuGre`, Canudas de Wit et al. 1995): a bristle state ``z`` [rad] per joint,
  ``dz/dt = dq - sigma0 |dq| z / g(dq)``, ``g = F_c + (F_s - F_c) exp(-(dq / v_s)^2)``,
  ``F_L = sigma0 z + sigma1 dz/dt + sigma2 dq``; ``z(0) = 0``.
* ``actuator_bandwidth`` ``omega_a`` [rad/s]: the torque reaching the joint lags the command,
  ``d tau_a / dt = omega_a (tau - tau_a)``, ``tau_a(0) = 0``.
* ``torque_ripple`` (:class:`TorqueRipple`): ``tau_m = tau_a (1 + a sin(m q))``, ``m`` periods
  per revolution of the joint.
* ``encoder_counts`` ``N`` [counts/rev]: the position the controller sees (after the noise) is
  rounded to the encoder's step ``2 pi / N`` [rad], ``q_enc = step floor(q_meas / step + 1/2)``.
* ``elastic_joint`` (:class:`ElasticJoint`, the two-mass model of Spong 1987): a motor of
  inertia ``B`` [kg m^2] at angle ``theta`` drives the link through a spring ``K`` [N m/rad] and
  a damper ``D`` [N m s/rad]; the link of eq. (1) receives ``tau_s = K (theta - q) + D (dtheta
  - dq)`` in place of ``tau_m``, and ``B ddtheta = tau_m - tau_s``. The motor's angle carries
  the ripple (``sin(m theta)``); the friction models act on the link; the controller measures
  the link angle ``q`` (a link-side encoder). ``theta(0) = q(0)``, ``dtheta(0) = dq(0)``: the
  spring starts unloaded, as the torque starts at zero.

``z``, ``tau_a``, ``theta`` and ``dtheta`` are plant states: they are integrated with ``q`` and
``dq`` in every RK4 stage of the fused loop
(:func:`tdcontrol.simulation._loop.simulate_run_fx`). On a MuJoCo plant the engine integrates
``q`` and ``dq``, and :func:`engine_terms` gives the torque of each engine step from the step's
start state (held over the step, as the engine holds its applied torque) and moves ``z`` and
``tau_a`` over it exactly, ``dq`` and the command held. Without effects (``effects=None``, or a
:class:`PlantEffects` with all off) the loops take their usual path and the numbers are those of
a run without the argument, bit for bit. The effects run on the fused loop (the two-link arm,
:class:`~tdcontrol.plants.NumbaPlant`) and on MuJoCo plants (``plant.takes_effects``; the
elastic joint only on the fused loop); other plants (written in Python) refuse them.

The compiled helpers here (:func:`quantise`, :func:`effect_terms`) read the effects as data,
a flag word (``FX_*`` bits) and an array of shape ``(N_EFF, n)`` (rows ``E_*``), so that one
compiled loop serves every combination.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numba import njit

from .. import _trig as TR
from .. import _validate as v
from ..errors import ParameterError, ParameterTypeError, ShapeError

__all__ = ["PlantEffects", "Stribeck", "LuGre", "TorqueRipple", "ElasticJoint",
           "effects_kernel"]

# Bits of the flag word.
FX_STRIBECK, FX_LUGRE, FX_ENCODER, FX_LAG, FX_RIPPLE, FX_ELASTIC = 1, 2, 4, 8, 16, 32
# Rows of the parameter array (N_EFF, n).
E_FS, E_FC, E_VS, E_FV, E_DELTA, E_EPS = 0, 1, 2, 3, 4, 5  # Stribeck
E_S0, E_S1, E_S2, E_LFC, E_LFS, E_LVS = 6, 7, 8, 9, 10, 11  # LuGre
E_STEP = 12  # encoder step 2 pi / counts [rad]
E_BW = 13  # actuator bandwidth [rad/s]
E_RA, E_RM = 14, 15  # ripple amplitude [-], periods per revolution
E_K, E_D, E_B = 16, 17, 18  # elastic joint: stiffness, damping, motor inertia
N_EFF = 19


def _per_joint(owner: str, name: str, value, *, lo=None, hi=None, lo_open=False,
               hi_open=False):
    """A scalar or a vector of one value per joint (its length is checked at the run), in
    range; a float or a read-only array."""
    if isinstance(value, bool) or value is None:
        v.reject(owner, name, "be a real number or a vector of them", value, ParameterTypeError)
    if np.ndim(value) == 0:
        return v.check_number(owner, name, value, lo=lo, hi=hi, lo_open=lo_open,
                              hi_open=hi_open)
    if np.ndim(value) != 1 or len(value) == 0:
        raise ShapeError(f"{owner}.{name}: expected a scalar or one value per joint, got "
                         f"shape {np.shape(value)}", owner=owner, name=name, value=value)
    return v.check_per_joint(owner, name, value, len(value), lo=lo, hi=hi, lo_open=lo_open,
                             hi_open=hi_open)


def _listed(x):
    return x.tolist() if isinstance(x, np.ndarray) else x


class _PerJointModel:
    """A friction model of per-joint parameters: ``_BOUNDS`` holds each field's name, lower
    bound and whether the bound is open, in the order of the fields."""

    _BOUNDS: tuple = ()

    def __post_init__(self):
        own = type(self).__name__
        for name, lo, is_open in self._BOUNDS:
            object.__setattr__(self, name, _per_joint(own, name, getattr(self, name), lo=lo,
                                                      lo_open=is_open))

    def to_dict(self) -> dict:
        """The parameters by name (JSON-able)."""
        return {name: _listed(getattr(self, name)) for name, _lo, _open in self._BOUNDS}


@dataclass(frozen=True, eq=False)
class Stribeck(_PerJointModel):
    """Static friction with stiction and the Stribeck effect, added to the plant's own
    friction: ``F = (Fc + (Fs - Fc) exp(-|dq / vs|^delta)) sgn(dq) + Fv dq`` [N m].

    At ``dq = 0`` the sign is that of the plant's Coulomb friction, ``sgn(0) = 0``: a
    fixed-step integrator has no stuck phase, it crosses zero velocity (the friction then
    chatters in sign at a rest, bounded by ``Fs``). With ``smoothing = eps > 0`` the sign is
    ``tanh(dq / eps)``, which removes the chatter at the price of a creep below ``eps``.
    Each value is a scalar or one per joint.

    Args:
        Fs: breakaway (stiction) torque [N m], >= 0. Fc: Coulomb torque [N m], >= 0.
        vs: Stribeck velocity [rad/s], > 0. Fv: viscous coefficient [N m s/rad], >= 0.
        delta: Stribeck exponent, > 0 (2: Gaussian, 1: exponential).
        smoothing: ``eps`` of the ``tanh`` sign [rad/s], >= 0 (0: ``sgn``).
    """

    Fs: object
    Fc: object
    vs: object
    Fv: object = 0.0
    delta: object = 2.0
    smoothing: object = 0.0

    _BOUNDS = (("Fs", 0.0, False), ("Fc", 0.0, False), ("vs", 0.0, True), ("Fv", 0.0, False),
               ("delta", 0.0, True), ("smoothing", 0.0, False))


@dataclass(frozen=True, eq=False)
class LuGre(_PerJointModel):
    """The LuGre dynamic friction model (Canudas de Wit, Olsson, Astrom, Lischinsky 1995).

    ``dz/dt = dq - sigma0 |dq| z / g(dq)``, ``g(dq) = Fc + (Fs - Fc) exp(-(dq / vs)^2)``,
    ``F = sigma0 z + sigma1 dz/dt + sigma2 dq`` [N m], with the bristle deflection ``z``
    [rad] a plant state (``z(0) = 0``). At rest the bristles hold up to ``Fs`` (presliding
    displacement ``z = F / sigma0``). Stiff for a large ``sigma0``: the RK4 step
    ``h = dt / substeps`` must keep ``h sigma0 |dq| / g`` below about 2.5 (and
    ``h sigma1 sigma0 / M`` small), else the run diverges. Each value is a scalar or one per
    joint.

    Args:
        sigma0: bristle stiffness [N m/rad], > 0. sigma1: bristle damping [N m s/rad], >= 0.
        sigma2: viscous coefficient [N m s/rad], >= 0.
        Fc: Coulomb torque [N m], > 0. Fs: stiction torque [N m], > 0.
        vs: Stribeck velocity [rad/s], > 0.
    """

    sigma0: object
    sigma1: object
    sigma2: object
    Fc: object
    Fs: object
    vs: object

    _BOUNDS = (("sigma0", 0.0, True), ("sigma1", 0.0, False), ("sigma2", 0.0, False),
               ("Fc", 0.0, True), ("Fs", 0.0, True), ("vs", 0.0, True))


@dataclass(frozen=True, eq=False)
class TorqueRipple:
    """Cogging and commutation ripple: the torque that acts is ``tau_a (1 + a sin(m q))``.

    Args:
        amplitude: ``a``, a fraction of the torque, in ``[0, 1)``.
        periods: ``m``, ripple periods per revolution of the joint angle, >= 0 (for example
            the motor's pole pairs times the gear ratio).
    """

    amplitude: object
    periods: object

    def __post_init__(self):
        own = "TorqueRipple"
        object.__setattr__(self, "amplitude", _per_joint(own, "amplitude", self.amplitude,
                                                         lo=0.0, hi=1.0, hi_open=True))
        object.__setattr__(self, "periods", _per_joint(own, "periods", self.periods, lo=0.0))

    def to_dict(self) -> dict:
        """The parameters by name (JSON-able)."""
        return {"amplitude": _listed(self.amplitude), "periods": _listed(self.periods)}


@dataclass(frozen=True, eq=False)
class ElasticJoint(_PerJointModel):
    """A two-mass elastic joint (Spong 1987): the motor (inertia ``B``, angle ``theta``) drives
    the link through a spring and a damper,

    ``tau_s = K (theta - q) + D (dtheta - dq)``,  ``B ddtheta = tau_m - tau_s``,

    and ``tau_s`` takes the place of ``tau_m`` in eq. (1). The lowest resonance of a joint
    alone is about ``sqrt(K (1/B + 1/M_jj))`` [rad/s]; keep it below ``pi substeps / dt``
    (the RK4 step must resolve it). Each value is a scalar or one per joint.

    Args:
        stiffness: ``K`` [N m/rad], > 0. damping: ``D`` [N m s/rad], >= 0.
        motor_inertia: ``B``, the rotor's inertia reflected through the gear [kg m^2], > 0.
    """

    stiffness: object
    damping: object
    motor_inertia: object

    _BOUNDS = (("stiffness", 0.0, True), ("damping", 0.0, False),
               ("motor_inertia", 0.0, True))


_PARTS = {"stribeck": Stribeck, "lugre": LuGre, "torque_ripple": TorqueRipple,
          "elastic_joint": ElasticJoint}


@dataclass(frozen=True, eq=False)
class PlantEffects:
    """Effects of a real drive train added to the simulated plant (module docstring for the
    equations); every one off by default. Immutable and checked when built.

    Args:
        stribeck: a :class:`Stribeck` (or a mapping of its arguments), or None.
        lugre: a :class:`LuGre` (or a mapping), or None.
        encoder_counts: encoder counts per revolution [counts/rev], an integer >= 1 (scalar or
            per joint), or None: the controller's position is rounded to ``2 pi / counts``.
        actuator_bandwidth: the current loop's bandwidth ``omega_a`` [rad/s], > 0 (scalar or
            per joint), or None: first-order lag of time constant ``1 / omega_a`` [s].
        torque_ripple: a :class:`TorqueRipple` (or a mapping), or None.
        elastic_joint: an :class:`ElasticJoint` (or a mapping), or None (fused loop only).
    """

    stribeck: Stribeck | None = None
    lugre: LuGre | None = None
    encoder_counts: object = None
    actuator_bandwidth: object = None
    torque_ripple: TorqueRipple | None = None
    elastic_joint: ElasticJoint | None = None

    def __post_init__(self):
        own = "PlantEffects"
        for name, cls in _PARTS.items():
            value = getattr(self, name)
            if isinstance(value, Mapping):
                v.check_no_unknown(f"{own}.{name}", value, cls.__dataclass_fields__, what="key")
                value = cls(**value)
            if value is not None and not isinstance(value, cls):
                raise ParameterTypeError(f"{own}.{name} must be a {cls.__name__}, a mapping of "
                                         f"its arguments or None, got {type(value).__name__}",
                                         owner=own, name=name, value=value)
            object.__setattr__(self, name, value)
        if self.encoder_counts is not None:
            counts = _per_joint(own, "encoder_counts", self.encoder_counts, lo=1.0)
            whole = np.all(np.asarray(counts) == np.round(counts))
            if not whole:
                raise ParameterError(f"{own}.encoder_counts must be whole numbers >= 1, got "
                                     f"{v.fmt(self.encoder_counts)}", owner=own,
                                     name="encoder_counts", value=self.encoder_counts)
            object.__setattr__(self, "encoder_counts", counts)
        if self.actuator_bandwidth is not None:
            object.__setattr__(self, "actuator_bandwidth", _per_joint(
                own, "actuator_bandwidth", self.actuator_bandwidth, lo=0.0, lo_open=True))

    @property
    def active(self) -> tuple:
        """The names of the effects that are on, in field order."""
        return tuple(name for name in ("stribeck", "lugre", "encoder_counts",
                                       "actuator_bandwidth", "torque_ripple", "elastic_joint")
                     if getattr(self, name) is not None)

    def to_dict(self) -> dict:
        """The effects that are on, by name (JSON-able; the settings record of a run)."""
        out = {}
        for name in self.active:
            value = getattr(self, name)
            out[name] = value.to_dict() if hasattr(value, "to_dict") else _listed(value)
        return out

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={val!r}" for k, val in self.to_dict().items())
        return f"PlantEffects({inner})"


def effects_kernel(own: str, effects, n: int) -> tuple[int, np.ndarray]:
    """``(flags, eff)`` of ``effects`` for a plant of ``n`` joints: the ``FX_*`` word and the
    parameters, shape ``(N_EFF, n)`` rows ``E_*``; ``(0, zeros((N_EFF, n)))`` for None or no
    effect. ShapeError for a per-joint value of another length."""
    if effects is not None and not isinstance(effects, PlantEffects):
        raise ParameterTypeError(f"{own}.effects must be a PlantEffects or None, got "
                                 f"{type(effects).__name__}", owner=own, name="effects",
                                 value=effects)
    eff = np.zeros((N_EFF, n))
    flags = 0
    if effects is None:
        return flags, eff

    def put(row, part, name, value):
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 1 and arr.shape[0] != n:
            label = f"{part}.{name}" if part else name
            raise ShapeError(f"{own}.effects.{label}: expected a scalar or {n} values (one per "
                             f"joint), got {arr.shape[0]}", owner=own, name="effects",
                             value=value)
        eff[row] = arr

    if effects.stribeck is not None:
        flags |= FX_STRIBECK
        for row, name in ((E_FS, "Fs"), (E_FC, "Fc"), (E_VS, "vs"), (E_FV, "Fv"),
                          (E_DELTA, "delta"), (E_EPS, "smoothing")):
            put(row, "stribeck", name, getattr(effects.stribeck, name))
    if effects.lugre is not None:
        flags |= FX_LUGRE
        for row, name in ((E_S0, "sigma0"), (E_S1, "sigma1"), (E_S2, "sigma2"), (E_LFC, "Fc"),
                          (E_LFS, "Fs"), (E_LVS, "vs")):
            put(row, "lugre", name, getattr(effects.lugre, name))
    if effects.encoder_counts is not None:
        flags |= FX_ENCODER
        put(E_STEP, "", "encoder_counts", effects.encoder_counts)
        eff[E_STEP] = 2.0 * math.pi / eff[E_STEP]
    if effects.actuator_bandwidth is not None:
        flags |= FX_LAG
        put(E_BW, "", "actuator_bandwidth", effects.actuator_bandwidth)
    if effects.torque_ripple is not None:
        flags |= FX_RIPPLE
        put(E_RA, "torque_ripple", "amplitude", effects.torque_ripple.amplitude)
        put(E_RM, "torque_ripple", "periods", effects.torque_ripple.periods)
    if effects.elastic_joint is not None:
        flags |= FX_ELASTIC
        for row, name in ((E_K, "stiffness"), (E_D, "damping"), (E_B, "motor_inertia")):
            put(row, "elastic_joint", name, getattr(effects.elastic_joint, name))
    return flags, eff


@njit(cache=True)
def quantise(q_meas, eff):
    """Round the measured positions [rad] to the encoder's step ``eff[E_STEP]`` [rad] (round
    half up), in place."""
    for i in range(q_meas.shape[0]):
        step = eff[E_STEP, i]
        q_meas[i] = step * math.floor(q_meas[i] / step + 0.5)


@njit(cache=True, inline="always")
def _stribeck(eff, i, v):
    """The Stribeck friction of joint ``i`` at the velocity ``v`` [rad/s]:
    ``(Fc + (Fs - Fc) exp(-|v / vs|^delta)) sgn(v) + Fv v`` [N m], the sign ``tanh(v / eps)``
    with a smoothing ``eps > 0``."""
    eps = eff[E_EPS, i]
    sign = math.tanh(v / eps) if eps > 0.0 else (1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0))
    fc = eff[E_FC, i]
    level = fc + (eff[E_FS, i] - fc) * math.exp(-abs(v / eff[E_VS, i]) ** eff[E_DELTA, i])
    return level * sign + eff[E_FV, i] * v


@njit(cache=True, inline="always")
def _lugre_level(eff, i, v):
    """LuGre's ``g(v) = Fc + (Fs - Fc) exp(-(v / vs)^2)`` [N m] of joint ``i``."""
    lfc = eff[E_LFC, i]
    r = v / eff[E_LVS, i]
    return lfc + (eff[E_LFS, i] - lfc) * math.exp(-(r * r))


@njit(cache=True)
def effect_terms(flags, eff, q, dq, z, ta, th, dth, tau, u, dz, dta, ddth):
    """The effects at one RK4 stage, per joint: ``u`` the torque that reaches eq. (1),
    ``tau_m - F_S - F_L`` (with an elastic joint ``tau_s - F_S - F_L``) [N m]; ``dz`` the LuGre
    bristle rate [rad/s] (0 without LuGre); ``dta`` the actuator's rate
    ``omega_a (tau - tau_a)`` [N m/s] (0 without lag); ``ddth`` the motor's acceleration
    ``(tau_m - tau_s) / B`` [rad/s^2] (0 without an elastic joint).

    Args:
        flags, eff: the ``FX_*`` word and the ``(N_EFF, n)`` parameters.
        q [rad], dq [rad/s], z [rad], ta [N m], th [rad], dth [rad/s]: the stage's state.
        tau: the torque held [N m].
    """
    elastic = flags & FX_ELASTIC
    for i in range(q.shape[0]):
        v_i = dq[i]
        m = tau[i]
        dta[i] = 0.0
        if flags & FX_LAG:
            m = ta[i]
            dta[i] = eff[E_BW, i] * (tau[i] - ta[i])
        if flags & FX_RIPPLE:
            m = m * (1.0 + eff[E_RA, i] * TR.sin(eff[E_RM, i] * (th[i] if elastic else q[i])))
        ddth[i] = 0.0
        if elastic:
            spring = eff[E_K, i] * (th[i] - q[i]) + eff[E_D, i] * (dth[i] - v_i)
            ddth[i] = (m - spring) / eff[E_B, i]
            m = spring
        f = 0.0
        if flags & FX_STRIBECK:
            f += _stribeck(eff, i, v_i)
        dz[i] = 0.0
        if flags & FX_LUGRE:
            s0 = eff[E_S0, i]
            g = _lugre_level(eff, i, v_i)
            dz[i] = v_i - s0 * abs(v_i) * z[i] / g
            f += s0 * z[i] + eff[E_S1, i] * dz[i] + eff[E_S2, i] * v_i
        u[i] = m - f


# ----------------------------------------------------------------------------------------------
# Engine plants (MuJoCo): the effects per engine step, as torques the engine holds over it.

#: Rows of the effects' state on an engine plant, shape (FX_STATE_ROWS, n): the LuGre bristle
#: deflection z [rad] and the actuator torque tau_a [N m] (both 0 at t = 0).
FX_Z, FX_TA = 0, 1
FX_STATE_ROWS = 2


@njit(cache=True, nogil=True)
def engine_terms(flags, eff, h, q, dq, tau, zta, u, advance):
    """The torque ``u`` [N m] the effects let reach the joints over one engine step of ``h``
    [s] from the state ``q`` [rad], ``dq`` [rad/s] with the command ``tau`` [N m] held, and
    (``advance``) the effects' states ``zta`` (rows ``FX_Z``, ``FX_TA``) moved to the step's end.

    The engine holds ``u`` over its step (a zero-order hold at ``h``), as it holds the applied
    torque; ``dq`` and ``tau`` are held over the step too, which makes the lag and the bristle
    equation linear there, solved exactly:

    * actuator: ``tau_a(h) = tau_a + (1 - exp(-w h)) (tau - tau_a)``; the torque of the step is
      ``tau_a``'s mean over it, ``tau - (tau - tau_a) (1 - exp(-w h)) / (w h)`` (its impulse
      exact), times the ripple ``1 + a sin(m q)``;
    * LuGre: with ``a = sigma0 |dq| / g(dq)``, ``z(h) = z_ss + (z - z_ss) exp(-a h)``,
      ``z_ss = g sgn(dq) / sigma0`` (``z + dq h`` for ``a = 0``); the force of the step is
      ``sigma0 z_mean + sigma1 (z(h) - z) / h + sigma2 dq``, ``z_mean`` the mean of ``z`` over
      the step: exact and unconditionally stable in ``z`` however stiff (``a h`` large);
    * Stribeck: the fused loop's expression at ``dq`` (:func:`effect_terms`).
    """
    for i in range(q.shape[0]):
        v_i = dq[i]
        m = tau[i]
        if flags & FX_LAG:
            x = eff[E_BW, i] * h
            ta0 = zta[FX_TA, i]
            gap = tau[i] - ta0
            e1 = -math.expm1(-x)  # 1 - exp(-x), x > 0
            m = tau[i] - gap * (e1 / x)
            if advance:
                zta[FX_TA, i] = ta0 + e1 * gap
        if flags & FX_RIPPLE:
            m = m * (1.0 + eff[E_RA, i] * TR.sin(eff[E_RM, i] * q[i]))
        f = 0.0
        if flags & FX_STRIBECK:
            f += _stribeck(eff, i, v_i)
        if flags & FX_LUGRE:
            s0 = eff[E_S0, i]
            g = _lugre_level(eff, i, v_i)
            z0 = zta[FX_Z, i]
            x = s0 * abs(v_i) / g * h
            if x > 0.0:
                zs = g / s0 if v_i > 0.0 else -g / s0
                e1 = -math.expm1(-x)
                z1 = z0 + (zs - z0) * e1
                z_mean = z0 + (zs - z0) * (1.0 - e1 / x)
                dz_mean = (zs - z0) * e1 / h
            else:  # at rest (or a rate below the smallest double): dz/dt = dq
                z1 = z0 + v_i * h
                z_mean = z0 + 0.5 * v_i * h
                dz_mean = v_i
            f += s0 * z_mean + eff[E_S1, i] * dz_mean + eff[E_S2, i] * v_i
            if advance:
                zta[FX_Z, i] = z1
        u[i] = m - f


class EngineEffects:
    """The effects of one run on an engine plant that steps in Python (MuJoCo's stepping
    loop): their states, and :func:`engine_terms` per engine step (:meth:`step`).

    Args:
        flags, eff: the ``FX_*`` word and the ``(N_EFF, n)`` parameters (:func:`effects_kernel`).
    """

    def __init__(self, flags: int, eff: np.ndarray):
        self.flags = int(flags)
        self.eff = np.ascontiguousarray(eff, dtype=float)
        n = self.eff.shape[1]
        #: rows ``FX_Z`` (LuGre z [rad]) and ``FX_TA`` (actuator torque [N m]), shape (2, n)
        self.state = np.zeros((FX_STATE_ROWS, n))
        self._u = np.zeros(n)

    def reset(self) -> None:
        """The states at ``t = 0``: no bristle deflection, no actuator torque."""
        self.state[:] = 0.0

    def quantise(self, q_meas) -> None:
        """Round a measured position [rad] to the encoder's step in place (with an encoder)."""
        if self.flags & FX_ENCODER:
            quantise(q_meas, self.eff)

    def step(self, q, dq, tau, h: float) -> np.ndarray:
        """The torque [N m] of an engine step of ``h`` [s] from ``(q, dq)`` with ``tau`` held;
        the states move to the step's end. The returned array is reused by the next call."""
        engine_terms(self.flags, self.eff, float(h), q, dq, tau, self.state, self._u, True)
        return self._u

    def torque(self, q, dq, tau, h: float) -> np.ndarray:
        """The torque of :meth:`step` without moving the states (a new array)."""
        u = np.zeros(self._u.shape[0])
        engine_terms(self.flags, self.eff, float(h), q, dq, tau, self.state, u, False)
        return u


# ----------------------------------------------------------------------------------------------
# Flat names (sweep columns and axes): "encoder_counts", "stribeck.Fs", "lugre.sigma0", ...

#: Every parameter of a :class:`PlantEffects` by its flat name, ``"<part>.<field>"`` for the
#: fields of ``stribeck``, ``lugre`` and ``torque_ripple``.
EFFECT_PARAMETERS = (
    *(f"stribeck.{f}" for f in Stribeck.__dataclass_fields__),
    *(f"lugre.{f}" for f in LuGre.__dataclass_fields__),
    "encoder_counts", "actuator_bandwidth",
    *(f"torque_ripple.{f}" for f in TorqueRipple.__dataclass_fields__),
    *(f"elastic_joint.{f}" for f in ElasticJoint.__dataclass_fields__),
)


def flat_effects(table: Mapping) -> dict:
    """A table of :class:`PlantEffects` arguments (its parts as tables) by flat name:
    ``{"stribeck": {"Fs": 2.0}, "encoder_counts": 4096}`` -> ``{"stribeck.Fs": 2.0,
    "encoder_counts": 4096}``, in the order given."""
    out = {}
    for key, value in table.items():
        if key in _PARTS and isinstance(value, Mapping):
            for field_name, x in value.items():
                out[f"{key}.{field_name}"] = x
        else:
            out[key] = value
    return out


def nested_effects(flat: Mapping) -> dict:
    """The inverse of :func:`flat_effects`: the arguments of :class:`PlantEffects` (its parts
    as tables)."""
    out: dict = {}
    for name, value in flat.items():
        part, _, field_name = name.partition(".")
        if field_name:
            out.setdefault(part, {})[field_name] = value
        else:
            out[name] = value
    return out
