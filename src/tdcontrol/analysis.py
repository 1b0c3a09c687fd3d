"""The stability condition of time delay estimation (TDE) and a rule to choose ``M_bar``.

TDC replaces the unknown dynamics by their value one delay ago. The TDC literature's condition
on the constant inertia estimate ``M_bar``,

.. math:: \\lVert I - M(q)^{-1} \\bar M \\rVert_2 < 1

for every configuration ``q`` the arm visits, is sufficient for the estimate without latency
only; the sampled loop as it runs, with its velocity estimator and a latency, is analysed
exactly below ("The sampled loop, exactly"), and that is what :func:`delay_margin` and
:func:`suggest_M_bar` use. :func:`tde_condition` evaluates the left-hand side
on configurations sampled inside the joint limits; :func:`suggest_M_bar` picks a diagonal
``M_bar`` that meets the condition with a margin on those samples. Both work with any plant that
has ``mass_matrix(q)`` (the analytic :class:`~tdcontrol.plants.two_link.TwoLinkArm` as well as
:class:`~tdcontrol.plants.mujoco.MujocoPlant`).

Two measures are offered:

* ``"norm"`` (default): the induced 2-norm above, the literature's sufficient condition;
* ``"spectral"``: the spectral radius ``rho(I - M^-1 M_bar) = max_i |1 - mu_i|`` with ``mu_i``
  the eigenvalues of ``M^-1 M_bar`` (real and positive, as ``M^-1/2 M_bar M^-1/2`` is SPD). It
  never exceeds the norm and is below 1 exactly when ``0 < M_bar < 2 M(q)`` (Loewner order).

Expect values close to 1 on real arms: a constant diagonal ``M_bar`` can neither follow the
coupling of ``M(q)`` nor the spread of its eigenvalues over the workspace, so the best diagonal
measures about 0.94 (norm) and 0.87 (spectral) for the 2-DOF arm of the paper, and 0.97-0.99 for
the UR5, the Panda and the iiwa over their joint ranges (0.93 for the Panda at a single
configuration). Below 1 is stable without latency; the distance to 1 bounds how fast the TDE
error contracts there.

A sampled maximum is a lower bound of the true supremum over the workspace: use enough samples
and a margin.

**The sampled loop, exactly.** :func:`~tdcontrol.simulate` measures ``q_k`` at ``t_k``, the
controller sees it ``d_m`` samples late, and its torque acts ``d_a`` samples late, held over a
sample. The TDE of eq. (4) with ``L = dt`` is ``h_hat_k = tau_{k-1} - M_bar ddq_hat_k``, with
``ddq_hat_k = (v_k - v_{k-1}) / dt`` and ``v_k`` the backward difference of the seen position
(``velocity="difference"``, the default; noise variant A differentiates the clean position,
the same dynamics) or the measured velocity (``"measured"``). On an arm that is a pure
inertia over a sample, ``q_k - 2 q_{k-1} + q_{k-2} = dt^2 (a_{k-1} + a_{k-2}) / 2`` (the
zero-order hold), so the commanded torque obeys, per eigen-direction ``mu`` of
``M(q)^-1 M_bar`` and with ``d = d_m + d_a`` (only the sum enters):

.. math:: z^{d+2} - z^{d+1} + \\frac{\\mu}{2}(z + 1) = 0 \\quad\\text{(differences)},\\qquad
          z^{d+1} - z^{d} + \\mu = 0 \\quad\\text{(measured)}

(:func:`characteristic_polynomial`; ``L > dt`` and the ``accel_cutoff`` low-pass filter are
included there). Without latency the first is ``z^2 - (1 - mu/2) z + mu/2`` (``mu = 1``: two
poles of modulus 0.71), the second ``z = 1 - mu``, the poles :func:`acceleration_poles` has
always returned. Both are stable for ``0 < mu < critical_mu(d)`` (:func:`critical_mu`): 2.0,
0.83, 0.54, 0.40, 0.32, 0.26 for ``d = 0 ... 5`` with differences. A latency thus caps the
largest ``mu`` over the workspace, whatever the smallest, and :func:`delay_margin` gives the
largest latency an ``M_bar`` tolerates. Viscous damping ``B`` (MuJoCo ``damping``, the arm's
``Fv``) changes the sampled plant: :func:`loop_poles` and :func:`delay_margin` then use the
exact zero-order-hold plant ``M dq' = tau - B dq`` (:func:`_loop_matrices`), and a joint whose
damping dominates its inertia behaves like the inertia ``B dt`` (:func:`sampled_inertia`),
stable only below ``M_bar = B dt``. The model leaves out the outer loop (the law's feedback on
``e``, slower than the TDE loop at the rates the laws are meant for), the torque limits and
Coulomb friction. Friction does not stabilise an unstable loop, but it bounds it: the
oscillation stops growing once the joint's velocity reaches zero at each trough, where the
friction torque ``Fc sgn(dq)`` reverses and takes energy out. On case 1 with the paper's
``Fc = 5`` N m, TDC oscillates at the predicted frequency from one sample past the margin, as
without friction, but tracks as before for up to two more samples in that limit cycle: the
margin is where the loop goes unstable, never later than where tracking collapses.

**The controllers' estimators** (``velocity="kalman"``, ``filtered_tde=True``;
``docs/estimators.md``). The steady-state Kalman filter is linear and time-invariant, and it
is exact on a parabola, so its acceleration estimate is an all-pole filter of the second
difference of the position, per joint,

.. math:: \\hat{\\ddot q}_k = K_{ddq}\\,\\frac{(1 - z^{-1})^2}{D(z^{-1})}\\,q_k,\\qquad
          D(w) = \\det(I - (I - K H) F\\,w) = 1 + c_1 w + c_2 w^2 + c_3 w^3,

with ``K`` the filter's gain (:func:`tdcontrol.controllers.estimators.kalman_gain`, taken
with the controllers' own options and defaults) and ``F``, ``H`` its model; with the filter
seeded at rest, as the controllers seed it, this is its estimate sample for sample. In
each direction the loop is :func:`characteristic_polynomial`'s with the acceleration of
differences ``z^-1 (1 + z^-1) / 2`` replaced by ``K_ddq dt^2 z^-1 (1 + z^-1) / (2 D)``: a
degree-3 lag. Its critical ``mu`` depends on ``lambda = jerk_psd dt^5 / noise_std^2`` alone:
0.885, 0.562, 0.418, 0.332 for ``d = 0 ... 3`` at the default ``lambda = 1``, 0.585 at
``lambda = 0.1`` and 1.29 at ``lambda = 10`` without latency (2.0 with differences). The
filtered TDE, ``h_hat_k = F[tau]_{k-L} - M_bar F[ddq_hat]_{k-L+1}`` with both terms through
the low-pass ``F`` of coefficient ``alpha``, has the loop ``(1 - (1 - alpha) z^-1 - alpha
z^-L) tau = -alpha M_bar z^-(L-1) ddq_hat``: with ``L = dt`` the plain TDE's at ``alpha mu``
without the filter's lag, so its critical ``mu`` is the unfiltered one over ``alpha`` (4.29
with differences at ``accel_cutoff = 100`` Hz and 1 kHz). The damped plant, ``L > dt`` and
a latency enter as for differences (:func:`_general_loop_matrices`). Levant's
differentiator is nonlinear (its ``|e|^(2/3)`` and ``|e|^(1/2)`` terms have an unbounded gain
at ``e = 0``): it has no linearisation at rest, and every function here refuses
``velocity="levant"`` with a :class:`~tdcontrol.errors.ParameterError` that says so.
Measured on the two-link arm without Coulomb friction at a set point, ``M_bar = c M(q0)``
(every ``mu = c``): the simulated boundary in ``c`` lies 0.5 % to 2.5 % below the predicted one
with a weak outer loop (``kp = kd`` near 0), for differences, the Kalman filter at
``lambda = 0.1, 1, 10`` and the filtered TDE, with 0 and 1 sample of latency; TDC's default
outer loop (``kp = 100``, ``kd = 20`` at 1 kHz), which the model leaves out, lowers it by 2 %
(differences) to 8 % (the Kalman filter at ``lambda = 0.1``), inside the 3/4 that
:func:`suggest_M_bar` keeps (``docs/estimators.md``; ``tests/test_analysis_estimators.py``
checks the Kalman filter's at 4 % either side without the outer loop).

:func:`suggest_M_bar` shapes a diagonal (or full) ``M_bar`` for the spread of ``M(q)`` and
scales it into that region: without latency its guard ``mu_max <= 1 + max_negative_pole``
(1.5) is 3/4 of the critical 2; with a latency (or the Kalman filter's lag, or a low-pass:
whatever brings the critical value below 2) it keeps the same fraction of the critical value
of that loop. With such a cap every direction below it is slow, so the shape is then the one
of largest ``det M_bar`` (the largest geometric mean of the ``mu``) among those that spread
``mu`` within 3 % of the least (:data:`SPREAD_TOLERANCE`).

**Choosing M_bar.** The reasons for :func:`suggest_M_bar`'s rule, ``D`` its candidate
``M_bar``. Both criteria are convex (``mu_max`` is convex and ``mu_min`` concave in ``D``).
The optimum of "poles" spreads the ``mu`` as little as any ``D`` can (the ratio ``mu_max /
mu_min`` over the samples is minimal); on an arm whose inertia barely varies it is ``M`` itself
(every ``mu`` = 1). With a latency that min-max fixes only the worst direction at the worst
configuration: on an arm with a spread of 100 or more (the Panda's joints 1 and 3 align at
``q2 = 0``) every other joint may land anywhere below it, and with a latency, which caps
``mu_max`` at a fraction of ``critical_mu(d)``, where it lands decides the tracking (the
Panda's elbow got ``mu`` of 0.01, and the payload scenario tracked to 15 times its RMSE without
latency). As ``prod_i mu_i(q) = det D / det M_s(q)`` at every ``q``, the shape of largest
``det D`` within 3 % of the least spread is the largest geometric mean of the ``mu`` (each
direction's slow pole is about ``1 - mu``) that keeps the slowest mode within 3 % of its best;
convex too. Measured by closed-loop simulation (the verification of
:func:`~tdcontrol.studies.design.design` with one and two samples of latency:
``benchmarks/design_table.py``'s five arms at 1 kHz, 200 Hz and 50 Hz, and the xArm7 and
Kinova of ``example-robot-data`` at 1 kHz and 200 Hz), it turns 9 of 38 designs from "not met"
into "met" and none the other way. Where a design meets its tolerance either way, the chosen
law's worst RMSE changes by -56 % (the Panda at 1 kHz) to +12 % (the Kinova at 200 Hz); it
rises more only where neither shape meets it (the UR5 at 50 Hz: 4.6 to 6.2 and 13 to 39
degrees; the Panda at 200 Hz with two samples: 11 to 23). Smaller tolerances come closer to the
min-max shape's tracking there and lose most of the gain elsewhere (the Z1 at 1 kHz: "not met"
at 0.001); 0.1 or more (the largest ``det`` alone) turns the Kinova at 200 Hz into "not met".
The scale ``min(1, f s_c)`` (``f`` = 3/4 by default) follows the critical ``mu`` of
:func:`critical_mu`: 2.0, 0.83, 0.54, 0.40 for ``d = 0 ... 3`` with differences, 0.885, 0.562,
0.418, 0.332 with the Kalman filter's defaults. So ``latency_samples=0`` without ``dt`` is the
rule as it always was for differences and a measured velocity, and a joint whose damping
dominates its inertia gets about ``B dt`` (its sampled inertia), not its inertia.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from . import _validate as v
from ._memo import RecentResults
from .controllers import estimators as _est
from .errors import ParameterError

__all__ = ["TDECondition", "MbarSuggestion", "tde_condition", "suggest_M_bar",
           "acceleration_poles", "sample_configurations", "MEASURES", "MAX_NEGATIVE_POLE",
           "AccelerationPoles", "LoopSettings", "loop_settings", "LoopPoles", "loop_poles",
           "DelayMargin", "delay_margin", "characteristic_polynomial", "critical_mu",
           "plant_damping", "sampled_inertia", "ModelMbar", "VELOCITY_ESTIMATORS",
           "STRUCTURES", "MAX_LATENCY_SAMPLES", "SPREAD_TOLERANCE"]

#: Range [rad] sampled for joints without limits (one full turn: ``M`` is periodic in a hinge).
UNLIMITED_RANGE = (-math.pi, math.pi)

#: The stability measures :func:`tde_condition` can evaluate.
MEASURES = ("norm", "spectral")

#: Lowest acceleration-error pole :func:`suggest_M_bar` accepts (see the module notes).
MAX_NEGATIVE_POLE = 0.5
#: What :func:`suggest_M_bar` minimises: the sampled-loop poles, or the 2-norm (both guarded).
CRITERIA = ("poles", "norm")
#: With a latency, the fraction by which :func:`suggest_M_bar`'s "poles" lets ``mu_min /
#: mu_max`` over the samples fall below its best (the least spread) to buy a larger ``det``.
SPREAD_TOLERANCE = 0.03
#: The velocity estimators of the sampled loop: the simulator's velocity sources
#: (:func:`~tdcontrol.simulate`'s ``"difference"``, ``"measured"``) and the controllers'
#: linear estimator (``velocity="kalman"``, ``docs/estimators.md``).
VELOCITY_ESTIMATORS = ("difference", "measured", "kalman")
#: The controllers' estimators without a linear model of the loop (refused, with the reason).
NONLINEAR_ESTIMATORS = ("levant",)
#: The forms of ``M_bar`` :func:`suggest_M_bar` offers ("model" is model-assisted).
STRUCTURES = ("diagonal", "full", "model")
#: Largest latency the loop analysis accepts [samples] (the simulator's delay bound).
MAX_LATENCY_SAMPLES = 1000


@dataclass(frozen=True)
class TDECondition:
    """The TDE stability measure over sampled configurations.

    Attributes:
        value: ``max_q ||I - M(q)^-1 M_bar||_2`` (or the spectral radius) over the samples; TDE
            is stable when it is below 1.
        q_worst: the sample where the maximum is reached [rad], shape (n,).
        values: the measure at every sample, shape (n_samples,).
        samples: the sampled configurations [rad], shape (n_samples, n).
        M_bar: the ``M_bar`` evaluated [kg m^2], shape (n, n).
        measure: ``"norm"`` or ``"spectral"``.
    """

    value: float
    q_worst: np.ndarray
    values: np.ndarray
    samples: np.ndarray
    M_bar: np.ndarray
    measure: str = "norm"

    @property
    def ok(self) -> bool:
        """Whether the condition holds on every sample (``value < 1``)."""
        return self.value < 1.0

    def __float__(self) -> float:
        return self.value

    def __repr__(self) -> str:
        # The sample arrays run to thousands of rows: show the verdict, not the data.
        return (f"TDECondition(value={self.value:.4g}, ok={self.ok}, measure={self.measure!r}, "
                f"n_samples={len(self.values)}, q_worst={np.round(self.q_worst, 3).tolist()})")


@dataclass(frozen=True)
class MbarSuggestion:
    """A diagonal ``M_bar`` from :func:`suggest_M_bar`, chosen for the sampled loop.

    Attributes:
        M_bar: the diagonal [kg m^2], shape (n,).
        poles: ``(lowest, highest)`` acceleration-error pole ``1 - mu`` over the samples.
        worst_pole: the predicted worst pole ``max |1 - mu|`` (the spectral radius of
            ``I - M^-1 M_bar``); the TDE error shrinks by this factor per sample at worst.
        target: the highest pole aimed at, ``1 - margin``.
        max_negative_pole: the lowest pole accepted is ``-max_negative_pole``.
        ok: whether ``poles`` lie in ``[-max_negative_pole, 1 - margin]`` on every sample.
        value: the measure ``condition.measure`` of ``M_bar`` (continuous-time condition).
        condition: the full :class:`TDECondition` of ``M_bar``.
        sample_poles: every pole at every sample, ascending per sample, shape (n_samples, n).
    """

    M_bar: np.ndarray
    poles: tuple
    worst_pole: float
    target: float
    max_negative_pole: float
    ok: bool
    value: float
    condition: TDECondition
    sample_poles: np.ndarray
    loop: LoopPoles | None = None
    structure: str = "diagonal"
    scale: float = 1.0
    critical_scale: float = math.inf

    @property
    def spectral_radius(self) -> float:
        """The worst pole modulus of the true sampled loop (``loop.spectral_radius``)."""
        return math.nan if self.loop is None else self.loop.spectral_radius

    @property
    def gain_margin(self) -> float:
        """How far ``M_bar`` may grow before the loop goes unstable: ``critical_scale /
        scale`` (2 / mu_max without latency)."""
        return self.critical_scale / self.scale

    def __repr__(self) -> str:
        shown = (repr(self.M_bar) if isinstance(self.M_bar, ModelMbar)
                 else np.round(self.M_bar, 4).tolist())
        return (f"MbarSuggestion(M_bar={shown}, "
                f"poles=({self.poles[0]:.3f}, {self.poles[1]:.3f}), "
                f"worst_pole={self.worst_pole:.4g}, spectral_radius={self.spectral_radius:.4g}, "
                f"ok={self.ok})")


# ----------------------------------------------------------------------------------------------
# sampling


def _bounds(plant, bounds) -> tuple[np.ndarray, np.ndarray]:
    n = plant.n
    if bounds is None:
        lim = getattr(plant, "joint_limits", None)
        if lim is None:
            lo, hi = np.full(n, UNLIMITED_RANGE[0]), np.full(n, UNLIMITED_RANGE[1])
        else:
            lim = np.asarray(lim, dtype=float)
            lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], UNLIMITED_RANGE[0])
            hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], UNLIMITED_RANGE[1])
    else:
        arr = v.check_array("tde_condition", "bounds", bounds, (n, 2))
        lo, hi = arr[:, 0], arr[:, 1]
    if np.any(hi < lo):
        raise ParameterError(f"tde_condition.bounds must have lower <= upper, got "
                             f"{v.fmt(np.stack([lo, hi], axis=1))}",
                             owner="tde_condition", name="bounds", value=bounds)
    return lo, hi


def sample_configurations(plant, n_samples: int = 1000, seed: int | None = 0,
                          bounds=None) -> np.ndarray:
    """Configurations drawn uniformly inside the joint limits.

    Args:
        plant: a plant with ``n`` (and optionally ``joint_limits``, shape (n, 2)).
        n_samples: how many.
        seed: seed of the ``numpy.random.Generator`` (None: fresh entropy).
        bounds: per-joint ``(lower, upper)`` [rad], shape (n, 2), overriding the limits;
            unlimited joints are sampled in ``[-pi, pi]``.

    Returns:
        Shape (n_samples, n) [rad].
    """
    n_samples = v.check_int("sample_configurations", "n_samples", n_samples, lo=1)
    if seed is not None:
        seed = v.check_int("sample_configurations", "seed", seed, lo=0)
    lo, hi = _bounds(plant, bounds)
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, size=(n_samples, plant.n))


# ----------------------------------------------------------------------------------------------
# the measures


class _Stack:
    """Mass matrices of the samples, factorised once for repeated evaluation.

    For the norm the inverses ``M^-1`` are kept; for the spectral radius the inverse Cholesky
    factors ``L^-1`` (``M = L L^T``), since ``M^-1 M_bar`` has the eigenvalues of the symmetric
    ``L^-1 M_bar L^-T``.
    """

    def __init__(self, Ms: np.ndarray, measure: str, weight: float = 1.0):
        self.measure = measure
        # Weight of the negative poles (mu - 1 > 0) against the positive ones in "spectral":
        # 1 is the spectral radius, 2 keeps every pole above -1/2 (suggest_M_bar).
        self.weight = weight
        self.n = Ms.shape[1]
        if measure == "norm":
            self.W = np.linalg.inv(Ms)
        else:
            self.W = np.linalg.inv(np.linalg.cholesky(Ms))

    def values(self, M_bar: np.ndarray) -> np.ndarray:
        """The measure of ``M_bar`` (shape (n, n)) at every sample."""
        if self.measure == "norm":
            return np.linalg.norm(np.eye(self.n) - self.W @ M_bar, ord=2, axis=(1, 2))
        mu = self.eigenvalues(M_bar)
        return np.maximum(np.abs(1.0 - mu[:, 0]), np.abs(1.0 - mu[:, -1]))

    def eigenvalues(self, M_bar: np.ndarray) -> np.ndarray:
        """Eigenvalues ``mu`` of ``M^-1 M_bar`` at every sample, ascending, shape (N, n)."""
        S = self.W @ M_bar @ np.swapaxes(self.W, 1, 2)
        return np.linalg.eigvalsh(0.5 * (S + np.swapaxes(S, 1, 2)))

    def worst(self, d: np.ndarray, subset=None) -> tuple[np.ndarray, int, np.ndarray]:
        """Measures of ``diag(d)``, the worst sample and a subgradient in ``d`` there."""
        W = self.W if subset is None else self.W[subset]
        if self.measure == "norm":
            A = np.eye(self.n) - W * d[None, None, :]
            vals = np.sqrt(np.maximum(
                np.linalg.eigvalsh(np.swapaxes(A, 1, 2) @ A)[:, -1], 0.0))
            k = int(np.argmax(vals))
            # ||A||_2 = u^T A v with the top singular pair; dA/dd_i = -M^-1[:, i] e_i^T.
            vr = np.linalg.eigh(A[k].T @ A[k])[1][:, -1]
            u = A[k] @ vr / max(vals[k], 1e-300)
            return vals, k, -(u @ W[k]) * vr
        S = (W * d[None, None, :]) @ np.swapaxes(W, 1, 2)
        c = self.weight
        vals, k, z, top = _guarded_worst(S, W, c)
        # d mu / d d_i = (L^-T x)_i^2 for the unit eigenvector x of mu.
        return vals, k, (c * z * z) if top else -(z * z)


def _guarded_worst(S: np.ndarray, W: np.ndarray, c: float):
    """For the stack ``S = W D W^T`` (its eigenvalues are the ``mu`` of ``M^-1 D``, with ``W``
    the inverse Cholesky factors of ``M``): per sample ``max(c (mu_max - 1), 1 - mu_min)``, the
    worst sample ``k``, and there ``z = W[k]^T x`` for the unit eigenvector ``x`` of the active
    end and whether that end is the top one (``d mu / dD = z z^T``)."""
    mu = np.linalg.eigvalsh(S)
    vals = np.maximum(c * (mu[:, -1] - 1.0), 1.0 - mu[:, 0])
    k = int(np.argmax(vals))
    w, X = np.linalg.eigh(S[k])
    top = c * (w[-1] - 1.0) >= 1.0 - w[0]
    return vals, k, W[k].T @ X[:, -1 if top else 0], top


class _GuardedNorm:
    """The objective of :func:`suggest_M_bar`: ``max(||I - M^-1 D||_2, c (mu_max - 1))`` per
    sample, the 2-norm (which bounds every pole ``1 - mu`` in magnitude, and the transient
    growth of the time-varying recursion) guarded on the negative side by ``c = 1 /
    max_negative_pole``: where it is active, no pole lies below ``-1/c``."""

    def __init__(self, Ms: np.ndarray, weight: float):
        self.norm = _Stack(Ms, "norm")
        self.poles = _Stack(Ms, "spectral", weight=weight)
        self.weight = weight
        self.n = Ms.shape[1]

    def values(self, M_bar):
        mu = self.poles.eigenvalues(M_bar)
        return np.maximum(self.norm.values(M_bar), self.weight * (mu[:, -1] - 1.0))

    def worst(self, d, subset=None):
        vals_n, k_n, g_n = self.norm.worst(d, subset)
        W = self.poles.W if subset is None else self.poles.W[subset]
        S = (W * d[None, None, :]) @ np.swapaxes(W, 1, 2)
        mu_top = np.linalg.eigvalsh(S)[:, -1]
        top = self.weight * (mu_top - 1.0)
        vals = np.maximum(vals_n, top)
        k = int(np.argmax(vals))
        if top[k] > vals_n[k]:
            x = np.linalg.eigh(S[k])[1][:, -1]
            z = W[k].T @ x
            return vals, k, self.weight * z * z
        if k == k_n:
            return vals, k, g_n
        # The norm is active at a sample other than its own worst: its subgradient there.
        _, _, g = self.norm.worst(d, np.array([k]) if subset is None else subset[[k]])
        return vals, k, g


def _result(values, samples, M_bar, measure) -> TDECondition:
    k = int(np.argmax(values))
    for a in (values, samples):
        a.setflags(write=False)
    return TDECondition(value=float(values[k]), q_worst=samples[k].copy(), values=values,
                        samples=samples, M_bar=M_bar, measure=measure)


def _mass_stack(plant, samples) -> np.ndarray:
    return np.stack([np.asarray(plant.mass_matrix(q), dtype=float) for q in samples])


def tde_condition(plant, M_bar, n_samples: int = 1000, seed: int | None = 0,
                  bounds=None, measure: str = "norm") -> TDECondition:
    """``max_q ||I - M(q)^-1 M_bar||_2`` over configurations sampled in the joint limits.

    TDE is stable when this is below 1.

    Args:
        plant: any plant with ``n`` and ``mass_matrix(q)``.
        M_bar: a positive scalar, per-joint vector or SPD matrix [kg m^2].
        n_samples: number of configurations, drawn uniformly.
        seed: seed of the ``numpy.random.Generator`` (None: fresh entropy).
        bounds: per-joint sampling range [rad], shape (n, 2) (default: the plant's
            ``joint_limits``, ``[-pi, pi]`` where unlimited or unknown).
        measure: ``"norm"`` (the 2-norm) or ``"spectral"`` (the spectral radius).

    Returns:
        A :class:`TDECondition` (``float(result)`` is the maximum).
    """
    M_bar = v.check_mass_matrix("tde_condition", "M_bar", M_bar, plant.n)
    measure = v.check_choice("tde_condition", "measure", measure, MEASURES)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    stack = _Stack(_mass_stack(plant, samples), measure)
    return _result(stack.values(M_bar), samples, M_bar, measure)


# ----------------------------------------------------------------------------------------------
# the M_bar rule


def _ellipsoid(stack: _Stack, subset, center: np.ndarray, radius: float, tol: float = 1e-8,
               max_iter: int = 20000, cut=None) -> tuple[np.ndarray, float]:
    """Minimise the convex ``F(d)`` (the measure of ``diag(d)``, maximised over the samples in
    ``subset``) over ``d > 0`` by the central-cut ellipsoid method, starting from the ball of
    ``radius`` about ``center``.

    The method needs only a subgradient per step and stops when its bound on the optimality gap,
    ``sqrt(g^T P g)``, falls below ``tol``. ``cut(x)``, if given, replaces the feasibility test
    ``d > 0``: a cut vector where ``x`` is infeasible, else None.
    """
    n = center.shape[0]
    x = center.astype(float)
    P = np.eye(n) * radius**2
    best_x, best_f = x.copy(), np.inf
    for _ in range(max_iter):
        g = None if cut is None else cut(x)
        if g is not None:
            objective_cut = False
        elif cut is None and np.any(x <= 0.0):
            # Feasibility cut towards d > 0.
            g = np.zeros(n)
            g[int(np.argmin(x))] = -1.0
            objective_cut = False
        else:
            vals, k, g = stack.worst(x, subset)
            if vals[k] < best_f:
                best_x, best_f = x.copy(), float(vals[k])
            objective_cut = True
        Pg = P @ g
        gPg = float(g @ Pg)
        if gPg <= 0.0 or (objective_cut and math.sqrt(gPg) < tol):
            break
        step = Pg / math.sqrt(gPg)
        x = x - step / (n + 1)
        P = (n * n / (n * n - 1.0)) * (P - (2.0 / (n + 1)) * np.outer(step, step))
    return best_x, best_f


def _golden(f, a: float, b: float, tol: float) -> float:
    """Minimiser of a convex ``f`` on ``[a, b]``."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, e = b - g * (b - a), a + g * (b - a)
    fc, fe = f(c), f(e)
    while b - a > tol:
        if fc <= fe:
            b, e, fe = e, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, e, fe
            e = a + g * (b - a)
            fe = f(e)
    return 0.5 * (a + b)


def _best_profile(stack: _Stack, Ms: np.ndarray) -> np.ndarray:
    """``argmin_d max_q measure(diag(d))`` over the samples.

    Constraint generation keeps it cheap: the ellipsoid method runs on the currently worst
    samples, then all samples are checked and the violators added, until none is worse.
    """
    N, n = Ms.shape[0], Ms.shape[1]
    diag = np.diagonal(Ms, axis1=1, axis2=2)
    center = np.min(diag, axis=0)
    # Any d with a measure below 1 lies in the box 0 < d_i < 2 max_q M_ii; this ball holds it.
    radius = 4.0 * math.sqrt(n) * float(np.max(diag))
    if n == 1:
        return np.array([_golden(lambda s: float(np.max(stack.worst(np.array([s]))[0])),
                                 0.0, radius, 1e-12 * radius)])
    batch = min(N, 64)
    vals = stack.worst(center)[0]
    active = np.argsort(vals)[-batch:]
    d = center
    for _ in range(100):
        d, f_sub = _ellipsoid(stack, active, d, radius)
        vals = stack.worst(d)[0]
        worse = np.setdiff1d(np.flatnonzero(vals > f_sub + 1e-12), active)
        if worse.size == 0:
            break
        worse = worse[np.argsort(vals[worse])[-batch:]]
        active = np.union1d(active, worse)
    return d


class _LogBarrier:
    """The objective of :func:`_det_within_spread`: ``-sum_i log u_i`` (a single value, its
    gradient ``-1 / u``), in the interface of :meth:`_Stack.worst`."""

    def worst(self, u, subset=None):
        return np.array([-float(np.sum(np.log(u)))]), 0, -1.0 / u


def _det_within_spread(Ms: np.ndarray, d0: np.ndarray, tolerance: float) -> np.ndarray:
    """The diagonal [kg m^2] of largest ``det`` among those whose eigenvalues ``mu`` of
    ``M_s(q)^-1 diag(d)`` spread at most ``1 / (1 - tolerance)`` times as much as those of
    ``d0`` (the least spread, the min-max shape of "poles"):

    .. math:: \\max_d \\sum_i \\log d_i \\quad\\text{s.t.}\\quad \\mu_{max}(q) \\le 1,\\quad
              \\mu_{min}(q) \\ge (1 - \\text{tolerance})\\,\\rho\\quad\\forall q,\\qquad
              \\rho = \\frac{\\min_q \\mu_{min}(q; d_0)}{\\max_q \\mu_{max}(q; d_0)}.

    Convex (``mu_max`` is convex and ``mu_min`` concave in ``d``); solved by the ellipsoid
    method over ``u = d / d_hi`` (``d_hi = min_q M_ii``, which ``mu_max <= 1`` caps ``d`` by,
    so that ``0 < u <= 1``) with constraint generation on the samples. Returned with
    ``max_q mu_max = 1``; ``d0`` itself is feasible, so the ``det`` is never below its own.
    """
    n = Ms.shape[1]
    mu0 = _mu_stack(Ms, np.diag(d0))
    d0 = d0 / float(mu0[:, -1].max())
    if n == 1:
        return d0
    t = (1.0 - tolerance) * float(mu0[:, 0].min() / mu0[:, -1].max())
    d_hi = np.min(np.diagonal(Ms, axis1=1, axis2=2), axis=0)
    # In u, M_s becomes S M_s S with S = diag(d_hi)^-1/2 (the same mu for diag(u)).
    r = 1.0 / np.sqrt(d_hi)
    W = np.linalg.inv(np.linalg.cholesky(Ms * r[None, :, None] * r[None, None, :]))
    active = np.union1d(np.argsort(mu0[:, -1])[-16:], np.argsort(mu0[:, 0])[:16])

    def cut(u):
        """A cut towards feasibility on the active samples, or None where ``u`` is feasible."""
        if np.any(u <= 0.0):
            g = np.zeros(n)
            g[int(np.argmin(u))] = -1.0
            return g
        Wa = W[active]
        S = (Wa * u[None, None, :]) @ np.swapaxes(Wa, 1, 2)
        mu = np.linalg.eigvalsh(S)
        over, under = mu[:, -1] - 1.0, t - mu[:, 0]
        k = int(np.argmax(np.maximum(over, under / max(t, 1e-300))))
        if over[k] <= 0.0 and under[k] <= 0.0:
            return None
        top = over[k] > 0.0 and over[k] >= under[k] / max(t, 1e-300)
        x = np.linalg.eigh(S[k])[1][:, -1 if top else 0]
        z = Wa[k].T @ x  # d mu / d u = z * z
        return z * z if top else -(z * z)

    best = d0 / d_hi
    for _ in range(30):
        # The ball about the centre of the box 0 < u <= 1 holds every feasible u.
        u, f = _ellipsoid(_LogBarrier(), None, np.full(n, 0.5), 0.5 * math.sqrt(n) + 0.1,
                          tol=1e-7, max_iter=400 * (n + 1) ** 2, cut=cut)
        if not math.isfinite(f):
            break  # no feasible point met: keep the min-max shape
        mu = np.linalg.eigvalsh((W * u[None, None, :]) @ np.swapaxes(W, 1, 2))
        bad = np.flatnonzero((mu[:, -1] > 1.0 + 1e-9) | (mu[:, 0] < t * (1.0 - 1e-9)))
        worse = np.setdiff1d(bad, active)
        if worse.size == 0:
            best = u
            break
        active = np.union1d(active, worse)
    d = best * d_hi
    d = d / float(_mu_stack(Ms, np.diag(d))[:, -1].max())
    # Never a smaller det than the start (the ellipsoid's tolerance, or an early stop).
    return d if np.sum(np.log(d)) >= np.sum(np.log(d0)) else d0


# ----------------------------------------------------------------------------------------------
# the sampled TDE loop, exactly


@dataclass(frozen=True)
class LoopSettings:
    """What the sampled TDE loop runs: the estimator and the latency (see the module notes).

    Attributes:
        velocity: ``"difference"`` (backward differences of the measured position, the
            default of :func:`~tdcontrol.simulate`; also noise variant A, which differentiates
            the clean position), ``"measured"`` (a velocity sensor) or ``"kalman"`` (the
            controllers' steady-state Kalman filter, ``velocity="kalman"``).
        latency_samples: ``d``, measurement delay plus actuation delay [samples], >= 0.
        L_samples: the TDE delay ``L / dt`` [samples], >= 1 (1: ``L = dt``, the default).
        alpha: coefficient of the acceleration low-pass filter, in (0, 1] (1: no filter;
            ``1 - exp(-2 pi f_c dt)`` for the controllers' ``accel_cutoff = f_c`` [Hz]).
        dt: the sample period [s], or None (then no damping is modelled).
        filtered_tde: the controllers' ``filtered_tde=True``: the TDE's torque low-passed by
            the filter of the acceleration (``alpha``).
        kalman_gains: for ``"kalman"``, the filter's steady-state gain of each joint in units
            of the sample, ``(K_q, dt K_dq, dt^2 K_ddq)`` (dimensionless; it depends on
            ``jerk_psd dt^5 / noise_std^2`` alone); ``()`` otherwise.
        velocity_options: the estimator's options after the controllers' defaults (as
            :attr:`Controller.velocity_options <tdcontrol.controllers.base.Controller>` shows
            them; ``jerk_psd`` None when no ``dt`` was given), or None.
    """

    velocity: str = "difference"
    latency_samples: int = 0
    L_samples: int = 1
    alpha: float = 1.0
    dt: float | None = None
    filtered_tde: bool = False
    kalman_gains: tuple = ()
    velocity_options: dict | None = field(default=None, compare=False)


def loop_settings(velocity: str = "difference", latency_samples: int = 0, *,
                  dt: float | None = None, L: float | None = None,
                  accel_cutoff: float | None = None, velocity_options=None,
                  filtered_tde: bool = False, n: int = 1, owner: str = "loop_settings"
                  ) -> LoopSettings:
    """Checked :class:`LoopSettings` from the controllers' units: ``L`` [s] (default ``dt``)
    and ``accel_cutoff`` [Hz] (default none) need ``dt`` [s].

    ``velocity_options`` and ``filtered_tde`` are the controllers' (``docs/estimators.md``):
    for ``velocity="kalman"`` a mapping of ``noise_std`` [rad] and ``jerk_psd`` [rad^2/s^5]
    (scalars or one value per joint of the ``n``), defaults those of
    :data:`tdcontrol.controllers.estimators.DEFAULT_OPTIONS` (``jerk_psd`` None: the ratio
    ``jerk_psd dt^5 / noise_std^2`` is :data:`~tdcontrol.controllers.estimators.KALMAN_RATIO`
    at any ``dt``; a ``jerk_psd`` given needs ``dt``). ``filtered_tde=True`` needs
    ``accel_cutoff``, as the controllers do.

    Raises:
        ParameterError: ``velocity="levant"`` (Levant's differentiator is nonlinear, with no
            linearisation at rest: no linear loop to analyse), an unknown estimator, options
            for an estimator that takes none, or out of range.
    """
    if isinstance(velocity, str) and velocity in NONLINEAR_ESTIMATORS:
        raise ParameterError(
            f"{owner}.velocity must be one of {', '.join(map(repr, VELOCITY_ESTIMATORS))} (the "
            f"estimators the sampled loop has a linear model of), got {velocity!r}: Levant's "
            "differentiator is nonlinear (its |e|^(2/3) sgn(e) and |e|^(1/2) sgn(e) terms have "
            "an unbounded gain at e = 0, so the loop has no linearisation at rest); choose "
            "M_bar for it by closed-loop simulation (tdcontrol design --velocity levant "
            "verifies by simulation)", owner=owner, name="velocity", value=velocity)
    velocity = v.check_choice(owner, "velocity", velocity, VELOCITY_ESTIMATORS)
    d = v.check_int(owner, "latency_samples", latency_samples, lo=0, hi=MAX_LATENCY_SAMPLES)
    if dt is not None:
        dt = v.check_number(owner, "dt", dt, lo=0.0, lo_open=True)
    for name, value in (("L", L), ("accel_cutoff", accel_cutoff)):
        if value is not None and dt is None:
            raise ParameterError(f"{owner}.{name} needs dt (it is in the controllers' units, "
                                 f"seconds or Hz), got {v.fmt(value)} with dt=None",
                                 owner=owner, name=name, value=value)
    L_samples = 1 if L is None else v.check_delay_samples(owner, L, dt)
    alpha = 1.0
    if accel_cutoff is not None:
        f_c = v.check_number(owner, "accel_cutoff", accel_cutoff, lo=0.0, lo_open=True)
        alpha = 1.0 - math.exp(-2.0 * math.pi * f_c * dt)
    filtered = v.check_bool(owner, "filtered_tde", filtered_tde)
    if filtered and accel_cutoff is None:
        raise ParameterError(
            f"{owner}.filtered_tde=True needs accel_cutoff [Hz] (and dt): the TDE's torque is "
            "low-passed by the filter of the acceleration estimate (without one both are "
            "unfiltered)", owner=owner, name="filtered_tde", value=filtered_tde)
    gains, options = _estimator_options(owner, velocity, velocity_options, n, dt)
    return LoopSettings(velocity=velocity, latency_samples=d, L_samples=L_samples,
                        alpha=alpha, dt=dt, filtered_tde=filtered, kalman_gains=gains,
                        velocity_options=options)


def _estimator_options(owner: str, velocity: str, options, n: int, dt: float | None):
    """``(kalman_gains, options)`` of :class:`LoopSettings` for ``velocity``: the Kalman
    filter's scaled gains per joint from the controllers' own check and gain
    (:func:`tdcontrol.controllers.estimators.check_estimator`), so the defaults are theirs."""
    if velocity != "kalman":
        if options is not None and (not hasattr(options, "keys") or len(options)):
            raise ParameterError(
                f"{owner}.velocity_options applies to velocity='kalman'; {velocity!r} takes "
                f"none, got {v.fmt(options)}", owner=owner, name="velocity_options",
                value=options)
        return (), None
    jerk = options.get("jerk_psd") if hasattr(options, "get") else None
    if dt is None and jerk is not None:
        raise ParameterError(
            f"{owner}.velocity_options['jerk_psd'] needs dt: the Kalman gain depends on "
            f"jerk_psd dt^5 / noise_std^2 (without jerk_psd the controllers' default makes "
            f"that ratio {_est.KALMAN_RATIO:g} at any dt), got jerk_psd = {v.fmt(jerk)} with "
            "dt=None", owner=owner, name="velocity_options", value=dict(options))
    h = 1.0 if dt is None else dt
    spec = _est.check_estimator(owner, "kalman", options, n, h)
    rows = spec.rows * np.array([[1.0], [h], [h * h]])
    gains = tuple(tuple(float(x) for x in rows[:, i]) for i in range(n))
    out = dict(spec.options)
    if dt is None:
        out["jerk_psd"] = None
    return gains, out


def _kalman_denominator(g) -> np.ndarray:
    """``det(I - A w)`` in ascending powers of ``w = z^-1``, shape (4,), for the Kalman
    filter's closed-loop matrix ``A = (I - K H) F`` in units of the sample (``F = [[1, 1,
    1/2], [0, 1, 1], [0, 0, 1]]``, ``K = g``, ``H = [1, 0, 0]``): ``1 - tr(A) w + (tr(A)^2 -
    tr(A^2)) w^2 / 2 - det(A) w^3``."""
    F = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    A = F - np.outer(np.asarray(g, dtype=float), F[0])
    tr = float(np.trace(A))
    return np.array([1.0, -tr, 0.5 * (tr * tr - float(np.trace(A @ A))),
                     -float(np.linalg.det(A))])


def _estimator_tf(s: LoopSettings, joint: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(N, D)``: the acceleration estimate of one joint over the plant's acceleration on a
    pure inertia held over the sample, ``ddq_hat = N(z^-1) / D(z^-1) a``, in ascending powers
    of ``z^-1``.

    With ``q_k - 2 q_{k-1} + q_{k-2} = dt^2 (a_{k-1} + a_{k-2}) / 2`` (the zero-order hold):
    differences ``N = z^-1 (1 + z^-1) / 2``, ``D = 1``; a measured velocity ``N = z^-1``,
    ``D = 1``; the Kalman filter ``N = g_2 z^-1 (1 + z^-1) / 2``, ``D = det(I - A z^-1)``
    (:func:`_kalman_denominator`, ``g_2 = dt^2 K_ddq``). The Kalman filter's estimate is that
    all-pole filter of the second difference, ``ddq_hat = K_ddq (1 - z^-1)^2 q / D``: the
    filter is exact on a parabola, so its transfer from ``q`` has a double zero at ``z = 1``
    whose cofactor is the constant ``e_3' adj(I) K = K_ddq``.
    """
    if s.velocity == "measured":
        return np.array([0.0, 1.0]), np.array([1.0])
    if s.velocity == "difference":
        return np.array([0.0, 0.5, 0.5]), np.array([1.0])
    g = s.kalman_gains[joint]
    return g[2] * np.array([0.0, 0.5, 0.5]), _kalman_denominator(g)


def _uniform(s: LoopSettings) -> bool:
    """Whether every joint runs the same estimator (then the loop splits by eigen-direction)."""
    return len(set(s.kalman_gains)) <= 1


def characteristic_polynomial(mu: float, latency_samples: int = 0, *,
                              velocity: str = "difference", L_samples: int = 1,
                              alpha: float = 1.0, velocity_options=None,
                              filtered_tde: bool = False, dt: float | None = None
                              ) -> np.ndarray:
    """Coefficients (highest power of ``z`` first) of the TDE loop of one eigen-direction
    ``mu`` of ``M^-1 M_bar`` on an arm without damping (module notes):

    .. math:: (1 - z^{-L})\\,(1 - (1-\\alpha) z^{-1})\\,D(z)
              + \\mu\\,\\alpha\\,N(z)\\,z^{-(d + L - 1)} = 0,

    ``N / D`` the acceleration estimate per unit acceleration of the plant
    (:func:`_estimator_tf`): ``N = z^-1 (1 + z^-1) / 2``, ``D = 1`` for backward differences,
    ``N = z^-1``, ``D = 1`` for a measured velocity, ``N = g_2 z^-1 (1 + z^-1) / 2``, ``D =
    det(I - (I - K H) F z^-1)`` (degree 3) for the Kalman filter; ``L`` the TDE delay in
    samples, ``d`` the latency, ``alpha`` the low-pass coefficient. With the filtered TDE
    (``filtered_tde=True``) the first factor is ``1 - (1 - alpha) z^-1 - alpha z^-L``
    (with ``L = 1`` the loop of the plain TDE with ``mu alpha`` and no filter). Multiplied out
    in powers of ``z``. With ``L = 1`` and no filter: ``z^(d+2) - z^(d+1) + (mu/2)(z + 1)``
    (differences), ``z^(d+1) - z^d + mu`` (measured).

    ``velocity_options`` are the controllers' (:func:`loop_settings`; the Kalman filter's
    ``jerk_psd`` needs ``dt`` [s], the default gain does not).
    """
    own = "characteristic_polynomial"
    mu = v.check_number(own, "mu", mu)
    s = loop_settings(velocity, latency_samples, dt=dt, velocity_options=velocity_options,
                      owner=own)
    Ls = v.check_int(own, "L_samples", L_samples, lo=1, hi=v.MAX_DELAY_SAMPLES)
    alpha = v.check_number(own, "alpha", alpha, lo=0.0, hi=1.0, lo_open=True)
    s = dataclasses.replace(s, L_samples=Ls, alpha=alpha,
                            filtered_tde=v.check_bool(own, "filtered_tde", filtered_tde))
    base, gain = _polynomial_parts(s)
    return base + mu * gain


def _polynomial_parts(s: LoopSettings):
    """``(A, B)``, the characteristic polynomial ``A + mu B`` of :func:`characteristic_polynomial`
    as coefficient arrays in ascending powers of ``z^-1`` (= descending powers of ``z``)."""
    d, Ls, alpha = s.latency_samples, s.L_samples, s.alpha
    if s.filtered_tde:
        # 1 - (1 - alpha) z^-1 - alpha z^-L = (1 - z^-1)(1 + alpha (z^-1 + ... + z^-(L-1))).
        A = np.convolve([1.0, -1.0], np.concatenate([[1.0], np.full(Ls - 1, alpha)]))
    else:
        one_minus_zL = np.zeros(Ls + 1)
        one_minus_zL[0], one_minus_zL[Ls] = 1.0, -1.0
        A = np.convolve(one_minus_zL, [1.0, -(1.0 - alpha)])
    N, D = _estimator_tf(s)
    if D.size > 1:
        A = np.convolve(A, D)
    B = np.concatenate([np.zeros(d + Ls - 1), alpha * N])
    size = max(A.size, B.size)
    return np.pad(A, (0, size - A.size)), np.pad(B, (0, size - B.size))


def _scalar_roots(mu: np.ndarray, s: LoopSettings) -> np.ndarray:
    """Roots of the characteristic polynomial at every ``mu`` (any shape), shape
    ``mu.shape + (degree,)``, from batched companion matrices."""
    A, B = _polynomial_parts(s)
    while A.size > 1 and A[-1] == 0.0 and B[-1] == 0.0:
        A, B = A[:-1], B[:-1]  # a root at z = 0 that no mu moves
    deg = A.size - 1
    flat = np.asarray(mu, dtype=float).ravel()
    coef = A[None, :] + flat[:, None] * B[None, :]  # monic: A[0] = 1, B[0] = 0
    C = np.zeros((flat.size, deg, deg))
    C[:, 0, :] = -coef[:, 1:]
    if deg > 1:
        C[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
    return np.linalg.eigvals(C).reshape(np.shape(mu) + (deg,))


def _scalar_radius(mu: np.ndarray, s: LoopSettings) -> np.ndarray:
    return np.max(np.abs(_scalar_roots(mu, s)), axis=-1)


def critical_mu(latency_samples: int = 0, *, velocity: str = "difference",
                L_samples: int = 1, alpha: float = 1.0, velocity_options=None,
                filtered_tde: bool = False, dt: float | None = None,
                tol: float = 1e-10) -> float:
    """The eigenvalue ``mu`` of ``M^-1 M_bar`` at which the TDE loop of an undamped arm
    becomes unstable: every ``0 < mu < critical_mu`` is stable (module notes).

    Backward differences, ``L = dt``, no filter: 2.0, 0.828, 0.536, 0.398, 0.317, 0.263 for
    ``d = 0 ... 5`` samples of latency (about ``1.3 / (d + 0.6)`` beyond); a measured
    velocity: 2.0, 1.0, 0.618, 0.445, 0.347, 0.285 (``2 sin(pi / (2 (2 d + 1)))``); the
    controllers' Kalman filter with its default options (``jerk_psd dt^5 / noise_std^2 =
    1``): 0.885, 0.562, 0.418, 0.332 for ``d = 0 ... 3``, and 0.585 without latency at the
    ratio 0.1 (``velocity_options={"noise_std": 1e-3, "jerk_psd": 1e8}`` with ``dt=1e-3``).
    The filtered TDE with ``L = dt`` is the plain TDE at ``mu alpha`` without a filter: its
    critical value is the unfiltered one over ``alpha``.
    Returns 0 when no positive ``mu`` is stable (e.g. some ``L > dt`` with a latency).
    """
    own = "critical_mu"
    s = loop_settings(velocity, latency_samples, dt=dt, velocity_options=velocity_options,
                      owner=own)
    s = dataclasses.replace(
        s, L_samples=v.check_int(own, "L_samples", L_samples, lo=1, hi=v.MAX_DELAY_SAMPLES),
        alpha=v.check_number(own, "alpha", alpha, lo=0.0, hi=1.0, lo_open=True),
        filtered_tde=v.check_bool(own, "filtered_tde", filtered_tde))
    return _critical_mu(s, tol)


def _critical_mu(s: LoopSettings, tol: float = 1e-10) -> float:
    key = (s.velocity, s.latency_samples, s.L_samples, s.alpha, s.filtered_tde,
           s.kalman_gains[:1], tol)
    if key in _CRITICAL_CACHE:
        return _CRITICAL_CACHE[key]
    # The first crossing of radius 1 on a geometric grid, then bisection (the filtered TDE
    # reaches 2 / alpha and beyond).
    grid = np.geomspace(1e-6, 4.0 / s.alpha if s.filtered_tde else 4.0, 400)
    stable = _scalar_radius(grid, s) < 1.0
    if not stable[0]:
        out = 0.0
    elif stable.all():
        out = float(grid[-1])
    else:
        j = int(np.argmin(stable))
        lo, hi = float(grid[j - 1]), float(grid[j])
        while hi - lo > tol * hi:
            mid = 0.5 * (lo + hi)
            if _scalar_radius(np.array([mid]), s)[0] < 1.0:
                lo = mid
            else:
                hi = mid
        out = lo
    _CRITICAL_CACHE[key] = out
    return out


_CRITICAL_CACHE: dict = {}


def plant_damping(plant, damping=None) -> np.ndarray:
    """The viscous damping matrix ``B`` [N m s/rad] of ``plant``, shape (n, n), symmetric and
    positive semidefinite.

    ``damping`` given (scalar, per joint or (n, n)) is taken as is; else it is read off the
    plant's ``friction(dq)`` as the slope ``(F(2 eps e_j) - F(eps e_j)) / eps`` of each column
    (``eps = 1e-3`` rad/s: the Coulomb part ``Fc sgn(dq)`` cancels), which is the MuJoCo
    ``damping`` of a :class:`~tdcontrol.plants.mujoco.MujocoPlant` (plus the scenarios' ``Fv``)
    and ``Fv`` of the two-link arm. A plant without ``friction`` has none.
    """
    own = "plant_damping"
    n = plant.n
    if damping is not None:
        arr = np.asarray(damping, dtype=float) if not isinstance(damping, bool) else None
        if arr is not None and arr.shape == (n, n):
            B = v.check_array(own, "damping", damping, (n, n))
        else:
            B = np.diag(v.check_per_joint(own, "damping", damping, n, lo=0.0))
    else:
        fn = getattr(plant, "friction", None)
        B = np.zeros((n, n))
        if fn is not None:
            eps = 1e-3
            for j in range(n):
                e = np.zeros(n)
                e[j] = eps
                B[:, j] = (np.asarray(fn(2.0 * e), dtype=float)
                           - np.asarray(fn(e), dtype=float)) / eps
        if not np.all(np.isfinite(B)):
            B = np.zeros((n, n))
    B = 0.5 * (B + B.T)
    w, V = np.linalg.eigh(B)
    return (V * np.maximum(w, 0.0)) @ V.T


def _zoh(Ms: np.ndarray, B: np.ndarray, dt: float):
    """The exact zero-order-hold discretisation over ``dt`` of ``M dq' = tau - B dq`` at every
    sample (``Ms`` shape (N, n, n)): ``dq+ = Phi dq + Gam tau``, ``q+ - q = Psi dq + The tau``.

    With ``M = L L^T`` and ``L^-1 B L^-T = V diag(lam) V^T``, ``P = L^-T V``: ``M^-1 B = P lam
    P^-1``, ``Phi = P e^(-lam dt) P^-1``, ``Psi = P psi P^-1``, ``Gam = P psi P^T``,
    ``The = P theta P^T`` (``P^-1 = V^T L^T``, ``M^-1 = P P^T``) with ``psi = (1 - e^(-lam
    dt)) / lam`` and ``theta = (dt - psi) / lam`` (``dt``, ``dt^2 / 2`` at ``lam = 0``).
    """
    Lc = np.linalg.cholesky(Ms)
    Linv = np.linalg.inv(Lc)
    S = Linv @ B @ np.swapaxes(Linv, 1, 2)
    lam, V = np.linalg.eigh(0.5 * (S + np.swapaxes(S, 1, 2)))
    lam = np.maximum(lam, 0.0)
    x = lam * dt
    small = x < 1e-4
    xs = np.where(small, 1.0, x)
    psi = np.where(small, dt * (1.0 - x / 2.0 + x * x / 6.0), -np.expm1(-xs) / xs * dt)
    theta = np.where(small, dt * dt * (0.5 - x / 6.0 + x * x / 24.0),
                     dt * dt * (xs + np.expm1(-xs)) / (xs * xs))
    phi = np.exp(-x)
    P = np.swapaxes(Linv, 1, 2) @ V
    Pinv = np.swapaxes(V, 1, 2) @ np.swapaxes(Lc, 1, 2)
    PT = np.swapaxes(P, 1, 2)
    Phi = (P * phi[:, None, :]) @ Pinv
    Psi = (P * psi[:, None, :]) @ Pinv
    Gam = (P * psi[:, None, :]) @ PT
    The = (P * theta[:, None, :]) @ PT
    return Phi, Psi, Gam, The


def sampled_inertia(plant, q, dt: float, damping=None) -> np.ndarray:
    """The inertia the sampled loop sees at ``q`` [kg m^2], shape (n, n): ``dt Gam^-1`` with
    ``Gam`` the torque-to-velocity step of one held sample (:func:`_zoh`), so that a torque
    ``tau`` held over ``dt`` changes the velocity by ``dt M_s^-1 tau``.

    Without damping it is ``M(q)`` (armature included, as the plant reports it); with light
    damping ``M + B dt / 2``; where damping dominates (``B dt >> M``, a motor-side model with a
    tiny link inertia) it tends to ``B dt``: a wrist of 1e-5 kg m^2 with 1 N m s/rad of damping
    has ``M_s = 1.0e-3`` kg m^2 at 1 kHz, a hundred times its inertia.
    """
    own = "sampled_inertia"
    dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
    q = v.check_array(own, "q", q, (plant.n,))
    M = np.asarray(plant.mass_matrix(q), dtype=float)[None]
    Gam = _zoh(M, plant_damping(plant, damping), dt)[2][0]
    Ms = dt * np.linalg.inv(Gam)
    return 0.5 * (Ms + Ms.T)


def _sampled_stack(Ms: np.ndarray, B: np.ndarray, dt: float) -> np.ndarray:
    """:func:`sampled_inertia` at every sample of ``Ms`` (N, n, n) [kg m^2]: ``dt Gam^-1``
    (:func:`_zoh`), not symmetrised."""
    return np.stack([dt * np.linalg.inv(g) for g in _zoh(Ms, B, dt)[2]])


def _loop_matrices(Ms: np.ndarray, M_bar: np.ndarray, B: np.ndarray, s: LoopSettings
                   ) -> np.ndarray:
    """The closed TDE loop, one matrix per sample, shape (N, S, S) (module notes).

    The state at sample ``k``: the plant's velocity ``dq_k`` (and ``q_k - q_{k-1}`` for
    differences), the filter output ``f_{k-1}`` (only with a filter), and the torque
    increments ``w_{k-1} ... w_{k-D}``, ``D = d + L - 1``. Per sample: ``f_k = (1 - alpha)
    f_{k-1} + alpha v_k / dt`` with ``v_k`` the velocity estimate, ``w_k = -M_bar f_k -
    (w_{k-1} + ... + w_{k-L+1})``, and the plant moves under ``w_{k-D}``. ``M_bar`` shape
    (n, n) or (N, n, n).
    """
    if s.velocity == "kalman" or s.filtered_tde:
        return _general_loop_matrices(Ms, M_bar, B, s)
    N, n = Ms.shape[0], Ms.shape[1]
    dt, alpha = s.dt, s.alpha
    Phi, Psi, Gam, The = _zoh(Ms, B, dt)
    diff = s.velocity == "difference"
    ns = 2 * n if diff else n
    nf = n if alpha < 1.0 else 0
    D = s.latency_samples + s.L_samples - 1
    size = ns + nf + D * n
    Mb = np.broadcast_to(M_bar, (N, n, n))
    eye = np.eye(n)
    # v_k = C s_k; f_k = Fs s_k + Ff f_{k-1}; w_k = Ks s_k + Kf f_{k-1} + sum_i Kw_i w_{k-i}.
    C = np.zeros((n, ns))
    if diff:
        C[:, n:] = eye / dt
    else:
        C[:, :n] = eye
    Fs = alpha * C / dt
    Ks = -Mb @ Fs  # (N, n, ns)
    Kf = -(1.0 - alpha) * Mb
    T = np.zeros((N, size, size))
    As = np.zeros((N, ns, ns))
    As[:, :n, :n] = Phi
    Bs = Gam
    if diff:
        As[:, n:, :n] = Psi
        Bs = np.concatenate([Gam, The], axis=1)  # (N, ns, n)
    o_f, o_w = ns, ns + nf
    # Rows of the plant: s_{k+1} = As s_k + Bs u_k, u_k = w_{k-D} (w_k itself when D = 0).
    T[:, :ns, :ns] = As
    if D == 0:
        T[:, :ns, :ns] += Bs @ Ks
        if nf:
            T[:, :ns, o_f:o_f + n] = Bs @ Kf
    else:
        T[:, :ns, o_w + (D - 1) * n:o_w + D * n] = Bs
    if nf:
        T[:, o_f:o_f + n, :ns] = Fs
        T[:, o_f:o_f + n, o_f:o_f + n] = (1.0 - alpha) * eye
    if D > 0:
        # The newest increment w_k into the first slot, the others shifted down.
        T[:, o_w:o_w + n, :ns] = Ks
        if nf:
            T[:, o_w:o_w + n, o_f:o_f + n] = Kf
        for i in range(1, s.L_samples):
            T[:, o_w:o_w + n, o_w + (i - 1) * n:o_w + i * n] -= eye
        for r in range(1, D):
            T[:, o_w + r * n:o_w + (r + 1) * n, o_w + (r - 1) * n:o_w + r * n] = eye
    return T


def _general_loop_matrices(Ms: np.ndarray, M_bar: np.ndarray, B: np.ndarray, s: LoopSettings
                           ) -> np.ndarray:
    """The closed TDE loop of any estimator, with or without the filtered TDE, one matrix per
    sample, shape (N, S, S) (the form of :func:`_loop_matrices`, integrated once).

    Every estimator's acceleration is ``ddq_hat_k = (u_k - u_{k-1}) / dt`` for a velocity-like
    ``u``: the measured velocity, the backward difference ``(q_k - q_{k-1}) / dt``, or for the
    Kalman filter the all-pole filter of that difference (:func:`_estimator_tf`),

    .. math:: u_k = g_2 \\frac{q_k - q_{k-1}}{dt} - c_1 u_{k-1} - c_2 u_{k-2} - c_3 u_{k-3},

    ``1 + c_1 z^-1 + c_2 z^-2 + c_3 z^-3 = det(I - A z^-1)`` per joint (``A = (I - K H) F`` the
    filter's closed-loop matrix, ``g_2 = dt^2 K_ddq``), so that ``ddq_hat`` is the filter's
    acceleration estimate exactly (for the filter seeded at rest, as the controllers seed it).
    The state at sample ``k``: the plant's ``dq_k`` and ``q_k - q_{k-1}``, ``u_{k-1}, u_{k-2},
    u_{k-3}`` (Kalman), the low-pass output ``f_{k-1}`` (with a filter, plain TDE), and the
    torque ``w_{k-1} ... w_{k-D}``, ``D = d + L - 1``. Per sample, plain TDE: ``f_k = (1 -
    alpha) f_{k-1} + alpha u_k / dt`` and ``w_k = -M_bar f_k - (w_{k-1} + ... +
    w_{k-L+1})``; filtered TDE, where ``(1 - (1 - alpha) z^-1 - alpha z^-L) tau = -alpha
    M_bar z^-(L-1) ddq_hat`` divides by ``1 - z^-1`` and the low-pass cancels: ``w_k =
    -alpha M_bar u_k / dt - alpha (w_{k-1} + ... + w_{k-L+1})``. The plant moves under
    ``w_{k-D}``. Integrating once (``w`` is the torque less a constant that the outer loop
    sets) leaves out the neutral mode ``z = 1`` of a constant velocity, as the polynomials do.
    """
    N, n = Ms.shape[0], Ms.shape[1]
    dt, alpha = s.dt, s.alpha
    Phi, Psi, Gam, The = _zoh(Ms, B, dt)
    kal = s.velocity == "kalman"
    filt = s.filtered_tde
    nu = 3 * n if kal else 0
    nf = n if (alpha < 1.0 and not filt) else 0
    D = s.latency_samples + s.L_samples - 1
    o_u = 2 * n
    o_f = o_u + nu
    o_w = o_f + nf
    size = o_w + D * n
    eye = np.eye(n)
    Mb = np.broadcast_to(M_bar, (N, n, n))
    # u_k = U X_k (the same at every sample).
    U = np.zeros((n, size))
    if s.velocity == "measured":
        U[:, :n] = eye
    elif kal:
        g = np.array(s.kalman_gains, dtype=float)  # (n, 3)
        c = np.stack([_kalman_denominator(gi) for gi in g])  # (n, 4)
        U[:, n:2 * n] = np.diag(g[:, 2]) / dt
        for i in range(3):
            U[:, o_u + i * n:o_u + (i + 1) * n] = -np.diag(c[:, i + 1])
    else:
        U[:, n:2 * n] = eye / dt
    # The signal the TDE subtracts, g_k = G X_k, and w_k = W X_k.
    if filt:
        G = alpha * U / dt
    else:
        G = (alpha / dt) * U
        if nf:
            G[:, o_f:o_f + n] += (1.0 - alpha) * eye
    beta = alpha if filt else 1.0
    W = -Mb @ G  # (N, n, size)
    for i in range(1, s.L_samples):
        W[:, :, o_w + (i - 1) * n:o_w + i * n] -= beta * eye
    T = np.zeros((N, size, size))
    T[:, :n, :n] = Phi
    T[:, n:2 * n, :n] = Psi
    Bs = np.concatenate([Gam, The], axis=1)  # (N, 2n, n)
    if D == 0:
        T[:, :2 * n, :] += Bs @ W
    else:
        T[:, :2 * n, o_w + (D - 1) * n:o_w + D * n] += Bs
    if kal:
        T[:, o_u:o_u + n, :] = U
        T[:, o_u + n:o_u + 3 * n, o_u:o_u + 2 * n] = np.eye(2 * n)
    if nf:
        T[:, o_f:o_f + n, :] = G
    if D > 0:
        T[:, o_w:o_w + n, :] = W
        for r in range(1, D):
            T[:, o_w + r * n:o_w + (r + 1) * n, o_w + (r - 1) * n:o_w + r * n] = eye
    return T


@dataclass(frozen=True)
class LoopPoles:
    """The poles of the sampled TDE loop over sampled configurations (:func:`loop_poles`).

    Attributes:
        spectral_radius: the largest pole modulus over the samples; the loop is stable when
            it is below 1 (the TDE error shrinks by about this factor per sample at worst).
        q_worst: the sample where it is reached [rad], shape (n,).
        mu_worst: the eigenvalues of ``M(q_worst)^-1 M_bar`` there, ascending, shape (n,).
        poles_worst: every pole there, by decreasing modulus (complex).
        radii: the spectral radius at every sample, shape (n_samples,).
        mu: eigenvalues of ``M^-1 M_bar`` at every sample, ascending, shape (n_samples, n).
        samples: the configurations [rad], shape (n_samples, n).
        settings: the :class:`LoopSettings` analysed.
        damped: whether the plant's damping was modelled (the state-space model; otherwise
            the exact per-direction polynomials of an undamped arm).
    """

    spectral_radius: float
    q_worst: np.ndarray
    mu_worst: np.ndarray
    poles_worst: np.ndarray
    radii: np.ndarray
    mu: np.ndarray
    samples: np.ndarray
    settings: LoopSettings
    damped: bool

    @property
    def stable(self) -> bool:
        """Whether every sampled configuration is stable (``spectral_radius < 1``)."""
        return self.spectral_radius < 1.0

    def bandwidth(self, dt: float) -> float:
        """The TDE's own bandwidth [rad/s] at the sample period ``dt`` [s]: its slowest
        error mode decays as ``r^k = exp(-omega k dt)``, ``omega = -ln(r) / dt`` with ``r`` the
        spectral radius (0 when the loop is not stable). The default gains of a law without
        a robust term keep its bandwidth below this
        (:func:`~tdcontrol.controllers.gains_for_dt`'s ``tde_bandwidth``)."""
        dt = v.check_number("LoopPoles.bandwidth", "dt", dt, lo=0.0, lo_open=True)
        r = self.spectral_radius
        if not r < 1.0:
            return 0.0
        return math.inf if r <= 0.0 else -math.log(r) / dt

    def __repr__(self) -> str:
        s = self.settings
        return (f"LoopPoles(spectral_radius={self.spectral_radius:.4g}, stable={self.stable}, "
                f"velocity={s.velocity!r}, latency_samples={s.latency_samples}, "
                f"mu_worst={np.round(self.mu_worst, 4).tolist()}, n_samples={len(self.radii)})")


def _mu_stack(Ms: np.ndarray, M_bar: np.ndarray) -> np.ndarray:
    """Eigenvalues of ``M^-1 M_bar`` per sample, ascending (real: both SPD); ``M_bar`` shape
    (n, n) or (N, n, n)."""
    W = np.linalg.inv(np.linalg.cholesky(Ms))
    S = W @ M_bar @ np.swapaxes(W, 1, 2)
    return np.linalg.eigvalsh(0.5 * (S + np.swapaxes(S, 1, 2)))


def _is_damped(B: np.ndarray, s: LoopSettings) -> bool:
    return s.dt is not None and bool(np.any(B != 0.0))


def _uses_matrices(B: np.ndarray, s: LoopSettings) -> bool:
    """Whether the loop needs the state-space model (:func:`_loop_matrices`): damping, or a
    Kalman filter whose gain differs between joints (the loop then does not split by
    eigen-direction; such a gain comes from a ``jerk_psd``, which needs ``dt``)."""
    return _is_damped(B, s) or (s.dt is not None and not _uniform(s))


def _radii(Ms, M_bar, B, s: LoopSettings, mu=None, want_poles: bool = False):
    """Spectral radius per sample (and the poles of every sample when ``want_poles``).

    Undamped: the per-direction polynomial at each sample's extreme eigenvalues (the radius
    of one direction is quasi-convex in ``mu``: lowest below the optimum, rising to the
    critical value; checked for d = 0 ... 50), all directions when the poles are wanted or
    with ``L > dt``, a filter, the Kalman filter or the filtered TDE. Damped (or a Kalman
    gain that differs between joints): the loop matrices.
    """
    if _uses_matrices(B, s):
        eig = np.linalg.eigvals(_loop_matrices(Ms, M_bar, B, s))
        return np.max(np.abs(eig), axis=1), (eig if want_poles else None)
    if mu is None:
        mu = _mu_stack(Ms, M_bar)
    if (want_poles or s.L_samples != 1 or s.alpha != 1.0 or s.velocity == "kalman"
            or s.filtered_tde):
        roots = _scalar_roots(mu, s)  # (N, n, deg)
        return np.max(np.abs(roots), axis=(1, 2)), roots.reshape(mu.shape[0], -1)
    ends = np.stack([mu[:, 0], mu[:, -1]], axis=1)
    return np.max(_scalar_radius(ends, s), axis=1), None


def _by_modulus(p: np.ndarray) -> np.ndarray:
    return p[np.argsort(-np.abs(p), kind="stable")]


def _loop_result(Ms, M_bar, B, s, samples) -> LoopPoles:
    mu = _mu_stack(Ms, M_bar)
    radii, _ = _radii(Ms, M_bar, B, s, mu)
    k = int(np.argmax(radii))
    Mb_k = M_bar if M_bar.ndim == 2 else M_bar[k]
    _, poles = _radii(Ms[k:k + 1], Mb_k, B, s, mu[k:k + 1], want_poles=True)
    for a in (radii, mu, samples):
        a.setflags(write=False)
    return LoopPoles(spectral_radius=float(radii[k]), q_worst=samples[k].copy(),
                     mu_worst=mu[k].copy(), poles_worst=_by_modulus(poles[0]), radii=radii,
                     mu=mu, samples=samples, settings=s, damped=_is_damped(B, s))


def loop_poles(plant, M_bar, *, latency_samples: int = 0, velocity: str = "difference",
               dt: float | None = None, L: float | None = None,
               accel_cutoff: float | None = None, damping=None, n_samples: int = 1000,
               seed: int | None = 0, bounds=None, velocity_options=None,
               filtered_tde: bool = False) -> LoopPoles:
    """The true poles of the sampled TDE loop, as :func:`~tdcontrol.simulate` runs it, over
    configurations sampled in the joint limits (module notes).

    Without ``dt`` (or on a plant without damping) the arm is a pure inertia over a sample
    and each eigen-direction ``mu`` of ``M(q)^-1 M_bar`` has the poles of
    :func:`characteristic_polynomial`; with ``dt`` the plant's viscous damping
    (:func:`plant_damping`) enters through the exact sampled plant (:func:`_loop_matrices`).

    Args:
        plant: any plant with ``n`` and ``mass_matrix(q)`` (``friction(dq)`` for damping).
        M_bar: a positive scalar, per-joint vector or SPD matrix [kg m^2].
        latency_samples: measurement delay plus actuation delay [samples] (only the sum
            matters), 0 to ``MAX_LATENCY_SAMPLES``.
        velocity: ``"difference"`` or ``"measured"`` (as :func:`~tdcontrol.simulate`), or
            ``"kalman"``, the controllers' steady-state Kalman filter (``"levant"`` is
            refused: it has no linear model).
        dt: sample period [s]; needed for damping, ``L`` and ``accel_cutoff``.
        L: the TDE delay [s] (default ``dt``), as the controllers take it.
        accel_cutoff: the controllers' acceleration low-pass cut-off [Hz] (default none).
        damping: the viscous damping [N m s/rad] (scalar, per joint or (n, n)); default read
            from the plant (:func:`plant_damping`); 0 for none.
        n_samples, seed, bounds: as for :func:`tde_condition`.
        velocity_options: the estimator's options, as the controllers take them
            (:func:`loop_settings`; default: the controllers' defaults).
        filtered_tde: the controllers' filtered TDE (needs ``accel_cutoff``).

    Returns:
        A :class:`LoopPoles`.
    """
    own = "loop_poles"
    M_bar = v.check_mass_matrix(own, "M_bar", M_bar, plant.n)
    s = loop_settings(velocity, latency_samples, dt=dt, L=L, accel_cutoff=accel_cutoff,
                      velocity_options=velocity_options, filtered_tde=filtered_tde,
                      n=plant.n, owner=own)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    Ms = _mass_stack(plant, samples)
    B = plant_damping(plant, damping) if dt is not None else np.zeros((plant.n, plant.n))
    return _loop_result(Ms, M_bar, B, s, samples)


@dataclass(frozen=True)
class DelayMargin:
    """The latency the sampled TDE loop tolerates (:func:`delay_margin`).

    Attributes:
        samples: the largest latency ``d`` [samples] such that every sampled configuration is
            stable at every latency ``0 ... d``; -1 when it is unstable without latency.
        seconds: ``samples * dt`` [s] (-dt when unstable without latency).
        at_limit: True when ``samples == max_samples``: the true margin may be larger.
        radius: the worst spectral radius at ``samples`` (NaN when ``samples == -1``).
        unstable_radius: the worst spectral radius at ``samples + 1`` (None at the limit).
        q_worst: the configuration that becomes unstable first [rad]: the worst one at
            ``samples + 1`` (at ``samples`` when ``at_limit``), shape (n,).
        mu_worst: the eigenvalues of ``M(q_worst)^-1 M_bar``, ascending, shape (n,).
        poles: the poles at ``q_worst`` at that latency, by decreasing modulus (complex).
        radii: the worst spectral radius at each latency evaluated, ``0 ... samples + 1``.
        settings: the :class:`LoopSettings` (its ``latency_samples`` is that of ``poles``).
        damped: whether the plant's damping was modelled.
    """

    samples: int
    seconds: float
    at_limit: bool
    radius: float
    unstable_radius: float | None
    q_worst: np.ndarray
    mu_worst: np.ndarray
    poles: np.ndarray
    radii: np.ndarray
    settings: LoopSettings
    damped: bool

    def __int__(self) -> int:
        return self.samples

    def __repr__(self) -> str:
        more = "+" if self.at_limit else ""
        return (f"DelayMargin(samples={self.samples}{more}, seconds={self.seconds:.4g}, "
                f"radius={self.radius:.4g}, velocity={self.settings.velocity!r}, "
                f"mu_worst={np.round(self.mu_worst, 4).tolist()})")


def delay_margin(plant, M_bar, *, dt: float, velocity: str = "difference",
                 n_samples: int = 1000, seed: int | None = 0, bounds=None,
                 max_samples: int = 50, L: float | None = None,
                 accel_cutoff: float | None = None, damping=None, velocity_options=None,
                 filtered_tde: bool = False) -> DelayMargin:
    """The largest latency, in whole samples, that the sampled TDE loop tolerates on every
    sampled configuration (module notes).

    The latency is measurement delay plus actuation delay (:func:`~tdcontrol.simulate`'s
    ``measurement_delay + actuation_delay``): only their sum enters the TDE loop. On an
    undamped arm the margin follows from the largest eigenvalue of ``M^-1 M_bar`` alone:
    ``d`` is stable while ``mu_max < critical_mu(d)`` (:func:`critical_mu`); damping (read
    from the plant, or ``damping``) is modelled exactly through the sampled plant. The outer
    loop (the law's feedback on ``e``), the torque limits and Coulomb friction are not part
    of the model. On case 1 the loop oscillates at the predicted pole's frequency from
    exactly one latency past the margin (TDC, with and without friction); tracking collapses
    there or one sample later without friction, and up to two samples later with it,
    which holds the unstable loop in a limit cycle (``tests/test_analysis_delay.py``).

    Args:
        plant, M_bar: as for :func:`loop_poles`.
        dt: sample period [s].
        velocity, L, accel_cutoff, damping, velocity_options, filtered_tde: as for
            :func:`loop_poles`.
        n_samples, seed, bounds: as for :func:`tde_condition`.
        max_samples: the largest latency examined [samples], 0 to ``MAX_LATENCY_SAMPLES``.

    Returns:
        A :class:`DelayMargin` (``int(result)`` is the margin in samples).
    """
    own = "delay_margin"
    M_bar = v.check_mass_matrix(own, "M_bar", M_bar, plant.n)
    base = loop_settings(velocity, 0, dt=dt, L=L, accel_cutoff=accel_cutoff,
                         velocity_options=velocity_options, filtered_tde=filtered_tde,
                         n=plant.n, owner=own)
    d_max = v.check_int(own, "max_samples", max_samples, lo=0, hi=MAX_LATENCY_SAMPLES)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    Ms = _mass_stack(plant, samples)
    B = plant_damping(plant, damping)
    mu = _mu_stack(Ms, M_bar)
    damped = _uses_matrices(B, base)

    def at(d):
        return dataclasses.replace(base, latency_samples=d)

    if damped:
        # Screen on the samples that are worst without damping (largest mu on the sampled
        # inertia), then confirm on all of them.
        mu_s = _mu_stack(_sampled_stack(Ms, B, dt), M_bar)
        screen = np.argsort(mu_s[:, -1])[-min(len(samples), 64):]
    radii = []
    margin = -1
    worst = None
    for d in range(d_max + 1):
        if damped:
            r_screen, _ = _radii(Ms[screen], M_bar, B, at(d))
            r = np.full(len(samples), -np.inf)
            r[screen] = r_screen
        else:
            r, _ = _radii(Ms, M_bar, B, at(d), mu)
        radii.append(float(r.max()))
        if r.max() >= 1.0:
            worst = (d, int(np.argmax(r)))
            break
        margin = d
    if damped and margin >= 0:
        # The screened margin, confirmed on every sample (lowered while one is unstable).
        while margin >= 0:
            r, _ = _radii(Ms, M_bar, B, at(margin))
            if r.max() < 1.0:
                radii[margin] = float(r.max())
                break
            worst = (margin, int(np.argmax(r)))
            radii = radii[:margin + 1]
            radii[margin] = float(r.max())
            margin -= 1
    at_limit = worst is None
    if at_limit:
        r, _ = _radii(Ms, M_bar, B, at(margin), mu)
        worst = (margin, int(np.argmax(r)))
    d_w, k = worst
    _, poles = _radii(Ms[k:k + 1], M_bar, B, at(d_w), mu[k:k + 1], want_poles=True)
    radii = np.array(radii)
    radii.setflags(write=False)
    return DelayMargin(samples=margin, seconds=margin * base.dt, at_limit=at_limit,
                       radius=float(radii[margin]) if margin >= 0 else math.nan,
                       unstable_radius=None if at_limit else float(radii[d_w]),
                       q_worst=samples[k].copy(), mu_worst=mu[k].copy(),
                       poles=_by_modulus(poles[0]), radii=radii, settings=at(d_w),
                       damped=_is_damped(B, base))


class AccelerationPoles(tuple):
    """``(lowest, highest)`` pole ``1 - mu`` (a plain tuple for the callers of old), with the
    true poles of the loop asked for in :attr:`loop` (a :class:`LoopPoles`)."""

    loop: LoopPoles

    def __new__(cls, lowest: float, highest: float, loop: LoopPoles):
        self = super().__new__(cls, (lowest, highest))
        self.loop = loop
        return self

    @property
    def lowest(self) -> float:
        return self[0]

    @property
    def highest(self) -> float:
        return self[1]


def acceleration_poles(plant, M_bar, n_samples: int = 1000, seed: int | None = 0,
                       bounds=None, *, velocity: str = "difference", latency_samples: int = 0,
                       dt: float | None = None, velocity_options=None,
                       accel_cutoff: float | None = None,
                       filtered_tde: bool = False) -> AccelerationPoles:
    """The lowest and highest pole ``1 - mu`` over configurations drawn in the joint limits
    (``mu`` the eigenvalues of ``M(q)^-1 M_bar``), and the true poles of the sampled loop.

    The pair ``(lowest, highest)`` is what this function always returned: the exact poles of
    the loop with a *measured* velocity and no latency (``z = 1 - mu``), and the highest one
    (``1 - mu_min``) remains the slowest mode of the loop with backward differences too. The
    loop :func:`~tdcontrol.simulate` runs by default differentiates the position: its poles
    are the roots of ``z^2 - (1 - mu/2) z + mu/2`` (mu = 1: modulus 0.71, not 0), and with
    ``d`` samples of latency those of ``z^(d+2) - z^(d+1) + (mu/2)(z + 1)``. They are in
    ``result.loop`` (:func:`loop_poles` for ``velocity``, ``latency_samples`` and, with
    ``dt``, the plant's damping): ``result.loop.spectral_radius < 1`` is the stability test.

    Args:
        plant, M_bar, n_samples, seed, bounds: as for :func:`tde_condition`.
        velocity, latency_samples, dt, velocity_options, accel_cutoff, filtered_tde: the loop
            of ``result.loop`` (:func:`loop_poles`).

    Returns:
        An :class:`AccelerationPoles`: the tuple ``(lowest, highest)`` with ``.loop``.
    """
    own = "acceleration_poles"
    M_bar = v.check_mass_matrix(own, "M_bar", M_bar, plant.n)
    s = loop_settings(velocity, latency_samples, dt=dt, accel_cutoff=accel_cutoff,
                      velocity_options=velocity_options, filtered_tde=filtered_tde,
                      n=plant.n, owner=own)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    Ms = _mass_stack(plant, samples)
    mu = _Stack(Ms, "spectral").eigenvalues(M_bar)
    B = plant_damping(plant) if dt is not None else np.zeros((plant.n, plant.n))
    loop = _loop_result(Ms, M_bar, B, s, samples)
    return AccelerationPoles(float(1.0 - mu[:, -1].max()), float(1.0 - mu[:, 0].min()), loop)


@dataclass(frozen=True)
class ModelMbar:
    """A configuration-dependent ``M_bar(q) = scale * M_s(q)`` [kg m^2] from the model
    (:func:`suggest_M_bar` with ``structure="model"``).

    **Model-assisted, not model-free**: it needs the arm's mass matrix at every sample, which
    TDC exists to avoid; what it buys is the same ``mu = scale`` in every direction and
    configuration (while the model is right), so the loop sits at its best point everywhere.
    The controllers of this package take a constant ``M_bar``; call this object in your own
    loop (``tau = M_bar(q) v + h_hat`` with ``h_hat = tau_prev - M_bar(q) ddq_hat``).

    Attributes:
        plant: the model. scale: the factor on the sampled inertia.
        dt: the sample period [s] (None: ``M_s = M``). damping: ``B`` [N m s/rad], (n, n).
    """

    plant: object
    scale: float
    dt: float | None
    damping: np.ndarray

    def __call__(self, q) -> np.ndarray:
        """``M_bar(q)``, shape (n, n)."""
        M = np.asarray(self.plant.mass_matrix(np.asarray(q, dtype=float)), dtype=float)
        if self.dt is not None and np.any(self.damping != 0.0):
            Gam = _zoh(M[None], self.damping, self.dt)[2][0]
            M = self.dt * np.linalg.inv(Gam)
            M = 0.5 * (M + M.T)
        return self.scale * M

    def __repr__(self) -> str:
        return f"ModelMbar(scale={self.scale:.4g}, dt={self.dt}, model-assisted)"


class _FullSpectral:
    """The objective of the ``"poles"`` criterion over a full symmetric ``M_bar``,
    parametrised by its upper triangle ``x`` (:func:`_sym`)."""

    def __init__(self, Ms: np.ndarray, weight: float):
        self.W = np.linalg.inv(np.linalg.cholesky(Ms))
        self.weight = weight
        self.n = Ms.shape[1]
        self.iu = np.triu_indices(self.n)
        self.scale = np.where(self.iu[0] == self.iu[1], 1.0, 2.0)

    def matrix(self, x):
        D = np.zeros((self.n, self.n))
        D[self.iu] = x
        return D + np.triu(D, 1).T

    def cut(self, x):
        """A feasibility cut towards positive definite ``D(x)``, or None."""
        w, V = np.linalg.eigh(self.matrix(x))
        if w[0] > 0.0:
            return None
        z = V[:, 0]
        return -np.outer(z, z)[self.iu] * self.scale

    def worst(self, x, subset=None):
        W = self.W if subset is None else self.W[subset]
        D = self.matrix(x)
        S = W @ D @ np.swapaxes(W, 1, 2)
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        c = self.weight
        vals, k, z, top = _guarded_worst(S, W, c)
        g = np.outer(z, z)[self.iu] * self.scale
        return vals, k, (c * g) if top else -g


def _best_full(obj: _FullSpectral, d0: np.ndarray) -> np.ndarray:
    """The best full symmetric ``M_bar`` on the objective, from the diagonal optimum ``d0``,
    by the ellipsoid method with constraint generation (as :func:`_best_profile`)."""
    n = obj.n
    x = np.diag(d0)[obj.iu].astype(float)
    radius = 2.0 * math.sqrt(x.size) * float(np.max(d0))
    N = obj.W.shape[0]
    batch = min(N, 64)
    vals = obj.worst(x)[0]
    active = np.argsort(vals)[-batch:]
    best, best_f = x, float(np.max(vals))
    for _ in range(30):
        x, f_sub = _ellipsoid(obj, active, best, radius, tol=1e-7,
                              max_iter=40 * (n + 1) ** 4, cut=obj.cut)
        vals = obj.worst(x)[0] if obj.cut(x) is None else np.full(N, np.inf)
        if float(np.max(vals)) < best_f:
            best, best_f = x.copy(), float(np.max(vals))
        worse = np.setdiff1d(np.flatnonzero(vals > f_sub + 1e-12), active)
        if worse.size == 0:
            break
        active = np.union1d(active, worse[np.argsort(vals[worse])[-batch:]])
    return obj.matrix(best)


def _critical_scale(Ms, D0, B, s: LoopSettings, mu=None) -> tuple[float, np.ndarray]:
    """The scale ``s_c`` at which ``s_c D0`` makes the sampled loop unstable on some sample,
    and the radii at ``D0`` itself. Undamped: ``critical_mu / mu_max``; damped: bisection on
    the worst samples, confirmed on all (``D0`` (n, n) or a stack (N, n, n)); also for a
    Kalman gain that differs between joints."""
    mu = _mu_stack(Ms, D0) if mu is None else mu
    if not _uses_matrices(B, s):
        return _critical_mu(s) / float(mu[:, -1].max()), None
    Mss = _sampled_stack(Ms, B, s.dt)
    idx = np.argsort(_mu_stack(Mss, D0)[:, -1])[-min(len(Ms), 32):]
    for _ in range(5):
        sub = D0 if D0.ndim == 2 else D0[idx]

        def stable(c, sub=sub, idx=idx):
            return float(_radii(Ms[idx], c * sub, B, s)[0].max()) < 1.0

        lo, hi = 0.0, 1.0
        while stable(hi):
            lo, hi = hi, 2.0 * hi
            if hi > 1e6:
                return math.inf, None
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if stable(mid) else (lo, mid)
            if hi - lo < 1e-6 * hi:
                break
        r = _radii(Ms, lo * D0, B, s)[0]
        if r.max() < 1.0:
            return lo, None
        idx = np.union1d(idx, np.argsort(r)[-16:])
    return lo, None


def suggest_M_bar(plant, margin: float = 0.02, n_samples: int = 1000, seed: int | None = 0,
                  bounds=None, measure: str = "norm",
                  max_negative_pole: float = MAX_NEGATIVE_POLE,
                  criterion: str = "poles", *, latency_samples: int = 0,
                  velocity: str = "difference", dt: float | None = None,
                  structure: str = "diagonal", damping=None, velocity_options=None,
                  accel_cutoff: float | None = None,
                  filtered_tde: bool = False) -> MbarSuggestion:
    """``M_bar`` for the sampled loop: the best shape for the spread of ``M(q)``, scaled into
    the true stability region of the estimator and latency given (module notes; "Choosing
    M_bar" there gives the reasons for this rule and what it measured).

    **Shape.** With ``mu_i(q)`` the eigenvalues of ``M_s(q)^-1 D`` (``M_s`` the sampled inertia
    of :func:`sampled_inertia`, ``M`` itself without ``dt`` or damping) and ``c = 1 /
    max_negative_pole``, ``criterion="poles"`` (default) minimises

    .. math:: D^* = \\arg\\min_{D} \\max_q \\max\\big(1 - \\mu_{min}(q),\\
              c\\,(\\mu_{max}(q) - 1)\\big),

    and ``criterion="norm"`` the paper's 2-norm with the same guard,
    ``max_q max(||I - M^-1 D||_2, c (mu_max - 1))``, both convex and solved on the samples by
    the ellipsoid method, over diagonal ``D > 0`` (``structure="diagonal"``) or over symmetric
    positive definite ``D`` (``structure="full"``, "poles" only).

    **With a latency** (``latency_samples >= 1``, diagonal), ``"poles"`` breaks the ties of
    that min-max: the shape is the one of largest ``det D`` among those within
    :data:`SPREAD_TOLERANCE` (3 %) of the least spread, ``rho*`` the ratio of the min-max shape
    (solved on the samples by :func:`_det_within_spread`),

    .. math:: \\max_D \\sum_i \\log d_i \\quad\\text{s.t.}\\quad
              \\frac{\\min_q \\mu_{min}(q)}{\\max_q \\mu_{max}(q)} \\ge (1 - 0.03)\\,\\rho^*.

    **Scale.** ``D*`` keeps ``mu_max <= 1 + max_negative_pole``, a fraction ``f = (1 +
    max_negative_pole) / 2`` (0.75) of the critical value 2 of the loop without latency. With a
    latency, ``D*`` is scaled down to that same fraction of the loop's true limit:
    ``M_bar = min(1, f s_c) D*`` with ``s_c D*`` the first unstable scale, ``s_c =
    critical_mu(d) / mu_max`` on an undamped arm (:func:`critical_mu`) and by bisection on
    the exact damped loop otherwise. The Kalman filter (and an ``accel_cutoff`` low-pass) is
    scaled so even without latency, and shaped as with one.

    ``structure="model"`` returns a :class:`ModelMbar`, ``M_bar(q) = f_m M_s(q)`` with every
    ``mu = f_m = min(1, f critical_mu(d))``: **model-assisted** (it needs ``M(q)`` at run time,
    which TDC is meant to do without), for users who have a model; never the default.

    Args:
        plant: any plant with ``n`` and ``mass_matrix(q)`` (and ``friction(dq)``).
        margin: the highest pole ``1 - mu_min`` must stay at or below ``1 - margin``, in (0, 1).
        n_samples: number of configurations, drawn uniformly inside the joint limits.
        seed: seed of the ``numpy.random.Generator`` (None: fresh entropy).
        bounds: per-joint sampling range [rad], shape (n, 2) (default: the joint limits).
        measure: ``"norm"`` or ``"spectral"``: the continuous-time measure reported in
            ``value`` and ``condition`` (it does not change the choice).
        max_negative_pole: the guard (above), in (0, 1).
        criterion: ``"poles"`` or ``"norm"`` (above).
        latency_samples: measurement plus actuation delay the loop will run with [samples].
        velocity: ``"difference"`` or ``"measured"`` (the simulator's estimators), or
            ``"kalman"`` (the controllers' Kalman filter; ``"levant"`` is refused). With the
            Kalman filter the critical ``mu`` is below the guard (0.885 without latency at its
            default options), so ``M_bar`` is shaped and scaled as with a latency.
        dt: the sample period [s]: with it the plant's damping (:func:`plant_damping`) enters
            the shape (through ``M_s``) and the stability limit.
        structure: ``"diagonal"`` (default), ``"full"`` or ``"model"`` (above).
        damping: the viscous damping [N m s/rad] instead of the plant's (needs ``dt``).
        velocity_options: the estimator's options, as the controllers take them
            (:func:`loop_settings`; default: the controllers' defaults).
        accel_cutoff: the controllers' acceleration low-pass cut-off [Hz] (needs ``dt``).
        filtered_tde: the controllers' filtered TDE (needs ``accel_cutoff``).

    Returns:
        A :class:`MbarSuggestion`: ``M_bar``, the pole range of ``1 - mu``, the predicted
        spectral radius of the true loop, ...
    """
    margin, max_neg, measure, criterion, structure, s = _check_suggestion(
        plant.n, margin, max_negative_pole, measure, criterion, structure, latency_samples,
        velocity, dt, damping, velocity_options, accel_cutoff, filtered_tde)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    Ms = _mass_stack(plant, samples)
    B = plant_damping(plant, damping) if dt is not None else np.zeros((plant.n, plant.n))
    damped = _is_damped(B, s)
    Meff = _loop_inertia(Ms, B, dt, damped)
    frac = 0.5 * (1.0 + max_neg)  # f: the fraction of the critical mu kept
    if structure == "model":
        return _model_suggestion(plant, Ms, Meff, B, s, samples, margin, max_neg, measure,
                                 frac, dt if damped else None)
    # The loop's limit caps mu below the guard of the loop without latency (a latency, the
    # Kalman filter's lag, a low-pass): then only that cap and the spread matter.
    capped = s.latency_samples > 0 or _critical_mu(s) < 2.0 - 1e-6
    D0 = _shape(Meff, criterion, structure, max_neg, capped)
    return _scaled_suggestion(Ms, Meff, D0, B, s, samples, margin, max_neg, measure,
                              structure, frac, legacy=not capped and not damped)


def _check_suggestion(n, margin, max_negative_pole, measure, criterion, structure,
                      latency_samples, velocity, dt, damping, velocity_options, accel_cutoff,
                      filtered_tde) -> tuple:
    """:func:`suggest_M_bar`'s arguments checked (in the order of its signature): ``margin``,
    ``max_neg``, ``measure``, ``criterion``, ``structure`` and the :class:`LoopSettings` of
    the loop (:func:`loop_settings`)."""
    own = "suggest_M_bar"
    margin = v.check_number(own, "margin", margin, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    max_neg = v.check_number(own, "max_negative_pole", max_negative_pole, lo=0.0, hi=1.0,
                             lo_open=True, hi_open=True)
    measure = v.check_choice(own, "measure", measure, MEASURES)
    criterion = v.check_choice(own, "criterion", criterion, CRITERIA)
    structure = v.check_choice(own, "structure", structure, STRUCTURES)
    s = loop_settings(velocity, latency_samples, dt=dt, accel_cutoff=accel_cutoff,
                      velocity_options=velocity_options, filtered_tde=filtered_tde,
                      n=n, owner=own)
    if damping is not None and dt is None:
        raise ParameterError(f"{own}.damping needs dt, got {v.fmt(damping)} with dt=None",
                             owner=own, name="damping", value=damping)
    if structure == "full" and criterion != "poles":
        raise ParameterError(f"{own}.criterion must be 'poles' with structure='full', got "
                             f"{criterion!r}", owner=own, name="criterion", value=criterion)
    return margin, max_neg, measure, criterion, structure, s


def _loop_inertia(Ms, B, dt, damped: bool) -> np.ndarray:
    """The inertia the sampled loop sees at every sample [kg m^2], symmetrised: ``M_s`` of
    :func:`sampled_inertia` on a damped plant, ``M`` itself otherwise."""
    Meff = _sampled_stack(Ms, B, dt) if damped else Ms
    return 0.5 * (Meff + np.swapaxes(Meff, 1, 2))


def _model_suggestion(plant, Ms, Meff, B, s, samples, margin, max_neg, measure, frac,
                      dt) -> MbarSuggestion:
    """``structure="model"``: the :class:`ModelMbar` ``M_bar(q) = f_m M_s(q)`` (``dt`` None:
    ``M_s = M``), whose every ``mu`` is ``f_m = min(1, f s_c)``, ``s_c`` the critical scale of
    ``M_s`` itself and ``f = frac``."""
    # M_bar(q) = scale M_s(q): every mu equal, scaled to the fraction of the critical one.
    s_c = _critical_scale(Ms, Meff, B, s, mu=np.ones((len(Ms), Ms.shape[1])))[0]
    scale = min(1.0, frac * s_c)
    M_of_q = ModelMbar(plant=plant, scale=scale, dt=dt, damping=B)
    return _suggestion(Ms, Meff, scale * Meff, M_of_q, B, s, samples, margin, max_neg,
                       measure, "model", scale, s_c)


#: The shapes :func:`_shape` found, by the bytes of its samples and its options: a sweep or a
#: tuning study of a robot scenario asks for the same ``M_bar`` at every run (the same nominal
#: model, bounds and seed), and on a 7-joint arm the ellipsoid method takes seconds where the
#: run itself takes milliseconds. The 64 most recent, shared by threads.
_SHAPES = RecentResults(64)


def _shape(Meff, criterion: str, structure: str, max_neg: float, capped: bool) -> np.ndarray:
    """:func:`_find_shape`, remembered: the same samples and options give the same array (a
    copy: the caller may scale it in place)."""
    Meff = np.ascontiguousarray(Meff, dtype=float)
    key = (hashlib.sha256(Meff.tobytes()).digest(), Meff.shape, criterion, structure,
           float(max_neg), bool(capped))
    found = _SHAPES.get(key)
    if found is not None:
        return found.copy()
    D = _find_shape(Meff, criterion, structure, max_neg, capped)
    _SHAPES.put(key, D.copy())
    return D


def _find_shape(Meff, criterion: str, structure: str, max_neg: float,
                capped: bool) -> np.ndarray:
    """The shape ``D*`` (n, n) [kg m^2] of :func:`suggest_M_bar` on the samples ``Meff``: the
    min-max of ``criterion``, or with a ``capped`` loop (a latency, a lag) the largest ``det``
    within :data:`SPREAD_TOLERANCE` of the least spread; over symmetric ``D`` for "full"."""
    if criterion == "poles" and capped and structure == "diagonal":
        # With a latency the min-max shape is degenerate: only the worst direction at the
        # worst configuration is fixed, and the other joints land anywhere on the plateau
        # (on the Panda, its elbow at mu ~ 0.01). Among the shapes whose spread is within
        # SPREAD_TOLERANCE of the least, the one of largest det D makes every direction as
        # fast as the latency's cap allows (module notes). Scaled to mu_max = 1 +
        # max_negative_pole, the guard of the loop without latency.
        d0 = _best_profile(_Stack(Meff, "spectral", weight=1.0 / max_neg), Meff)
        d = _det_within_spread(Meff, d0, SPREAD_TOLERANCE) * (1.0 + max_neg)
    else:
        objective = (_Stack(Meff, "spectral", weight=1.0 / max_neg) if criterion == "poles"
                     else _GuardedNorm(Meff, 1.0 / max_neg))
        d = _best_profile(objective, Meff)
    if structure == "full":
        return _best_full(_FullSpectral(Meff, 1.0 / max_neg), d)
    return np.diag(d)


def _scaled_suggestion(Ms, Meff, D0, B, s, samples, margin, max_neg, measure, structure, frac,
                       legacy: bool) -> MbarSuggestion:
    """The suggestion of the shape ``D0`` scaled into the loop's stability region, ``M_bar =
    min(1, f s_c) D0`` (``f = frac``, ``s_c`` of :func:`_critical_scale`), or ``D0`` as it is
    where ``legacy`` (no cap and no damping: the guard alone keeps ``mu_max`` at ``f`` times
    the critical 2, the rule as it always was)."""
    s_c = _critical_scale(Ms, D0, B, s)[0]
    scale = 1.0 if legacy else min(1.0, frac * s_c)
    D = scale * D0
    shown = np.diag(D).copy() if structure == "diagonal" else D
    return _suggestion(Ms, Meff, D, shown, B, s, samples, margin, max_neg, measure, structure,
                       scale, s_c)


def _suggestion(Ms, Meff, D, shown, B, s, samples, margin, max_neg, measure, structure, scale,
                s_c) -> MbarSuggestion:
    """The :class:`MbarSuggestion` of ``D`` ((n, n), or a stack for the model form)."""
    mu = _mu_stack(Meff, D)
    lowest, highest = float(1.0 - mu[:, -1].max()), float(1.0 - mu[:, 0].min())
    loop = _loop_result(Ms, D, B, s, samples.copy())
    if D.ndim == 2:
        cond = _result(_Stack(Ms, measure).values(D), samples, D, measure)
        value = cond.value
    else:
        cond = None
        A = np.eye(D.shape[1]) - np.linalg.solve(Ms, D)
        value = float(np.max(np.linalg.norm(A, ord=2, axis=(1, 2))))
    if isinstance(shown, np.ndarray):
        shown.setflags(write=False)
    sample_poles = (1.0 - mu)[:, ::-1]
    sample_poles.setflags(write=False)
    target = 1.0 - margin
    guard_ok = lowest >= -max_neg - 1e-12 if s.latency_samples == 0 else True
    return MbarSuggestion(M_bar=shown, poles=(lowest, highest), sample_poles=sample_poles,
                          worst_pole=max(abs(lowest), abs(highest)), target=target,
                          max_negative_pole=max_neg,
                          ok=bool(highest <= target and guard_ok and loop.stable),
                          value=value, condition=cond, loop=loop, structure=structure,
                          scale=scale, critical_scale=s_c)
