"""The stability condition of time delay estimation (TDE) and a rule to choose ``M_bar``.

TDC replaces the unknown dynamics by their value one delay ago, which is stable when the
constant inertia estimate ``M_bar`` satisfies

.. math:: \\lVert I - M(q)^{-1} \\bar M \\rVert_2 < 1

for every configuration ``q`` the arm visits. :func:`tde_condition` evaluates the left-hand side
on configurations sampled inside the joint limits; :func:`suggest_M_bar` picks a diagonal
``M_bar`` that meets the condition with a margin on those samples. Both work with any plant that
has ``mass_matrix(q)`` (the analytic :class:`~tdcontrol.plants.two_link.TwoLinkArm` as well as
:class:`~tdcontrol.plants.mujoco.MujocoPlant`).

Two measures are offered:

* ``"norm"`` (default): the induced 2-norm above, the sufficient condition of the paper;
* ``"spectral"``: the spectral radius ``rho(I - M^-1 M_bar) = max_i |1 - mu_i|`` with ``mu_i``
  the eigenvalues of ``M^-1 M_bar`` (real and positive, as ``M^-1/2 M_bar M^-1/2`` is SPD). It
  never exceeds the norm and is below 1 exactly when ``0 < M_bar < 2 M(q)`` (Loewner order).

Expect values close to 1 on real arms: a constant diagonal ``M_bar`` can neither follow the
coupling of ``M(q)`` nor the spread of its eigenvalues over the workspace, so the best diagonal
measures about 0.94 (norm) and 0.87 (spectral) for the 2-DOF arm of the paper, and 0.97-0.99 for
the UR5, the Panda and the iiwa over their joint ranges (0.93 for the Panda at a single
configuration). Below 1 is stable; the distance to 1 bounds how fast the TDE error contracts.

A sampled maximum is a lower bound of the true supremum over the workspace: use enough samples
and a margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _validate as v
from .errors import ParameterError

__all__ = ["TDECondition", "MbarSuggestion", "tde_condition", "suggest_M_bar",
           "sample_configurations", "MEASURES"]

#: Range [rad] sampled for joints without limits (one full turn: ``M`` is periodic in a hinge).
UNLIMITED_RANGE = (-math.pi, math.pi)

#: The stability measures :func:`tde_condition` can evaluate.
MEASURES = ("norm", "spectral")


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
    """A diagonal ``M_bar`` from :func:`suggest_M_bar`.

    Attributes:
        M_bar: the diagonal [kg m^2], shape (n,).
        value: its measure over the samples.
        target: the value aimed at, ``1 - margin``.
        best: the smallest measure any diagonal reaches on the samples (that of ``profile``).
        ok: whether ``value <= target``.
        profile: the most robust diagonal ``d*`` [kg m^2], shape (n,); ``M_bar = scale * d*``.
        scale: the factor applied to ``profile`` (>= 1).
        condition: the full :class:`TDECondition` of ``M_bar``.
    """

    M_bar: np.ndarray
    value: float
    target: float
    best: float
    ok: bool
    profile: np.ndarray
    scale: float
    condition: TDECondition

    def __repr__(self) -> str:
        return (f"MbarSuggestion(M_bar={np.round(self.M_bar, 4).tolist()}, "
                f"value={self.value:.4g}, target={self.target:.4g}, ok={self.ok})")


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

    def __init__(self, Ms: np.ndarray, measure: str):
        self.measure = measure
        self.n = Ms.shape[1]
        if measure == "norm":
            self.W = np.linalg.inv(Ms)
        else:
            self.W = np.linalg.inv(np.linalg.cholesky(Ms))

    def values(self, M_bar: np.ndarray) -> np.ndarray:
        """The measure of ``M_bar`` (shape (n, n)) at every sample."""
        if self.measure == "norm":
            return np.linalg.norm(np.eye(self.n) - self.W @ M_bar, ord=2, axis=(1, 2))
        S = self.W @ M_bar @ np.swapaxes(self.W, 1, 2)
        mu = np.linalg.eigvalsh(0.5 * (S + np.swapaxes(S, 1, 2)))
        return np.maximum(np.abs(1.0 - mu[:, 0]), np.abs(1.0 - mu[:, -1]))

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
        mu = np.linalg.eigvalsh(S)
        vals = np.maximum(mu[:, -1] - 1.0, 1.0 - mu[:, 0])
        k = int(np.argmax(vals))
        # d mu / d d_i = (L^-T x)_i^2 for the unit eigenvector x of mu.
        w, X = np.linalg.eigh(S[k])
        top = w[-1] - 1.0 >= 1.0 - w[0]
        z = W[k].T @ X[:, -1 if top else 0]
        return vals, k, (z * z) if top else -(z * z)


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
               max_iter: int = 20000) -> tuple[np.ndarray, float]:
    """Minimise the convex ``F(d)`` (the measure of ``diag(d)``, maximised over the samples in
    ``subset``) over ``d > 0`` by the central-cut ellipsoid method, starting from the ball of
    ``radius`` about ``center``.

    The method needs only a subgradient per step and stops when its bound on the optimality gap,
    ``sqrt(g^T P g)``, falls below ``tol``.
    """
    n = center.shape[0]
    x = center.astype(float)
    P = np.eye(n) * radius**2
    best_x, best_f = x.copy(), np.inf
    for _ in range(max_iter):
        if np.any(x <= 0.0):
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
        return np.array([_golden(lambda s: float(np.max(stack.values(np.array([[s]])))),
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


def _largest_scale(stack: _Stack, d: np.ndarray, target: float) -> float:
    """The largest ``s >= 1`` whose ``diag(s d)`` measures at most ``target``, given that
    ``s = 1`` does (the measure is convex in ``s``, so bisection applies)."""

    def f(s):
        return float(np.max(stack.values(np.diag(s * d))))

    lo, hi = 1.0, 2.0
    while f(hi) <= target:
        lo, hi = hi, 2.0 * hi
        if hi > 1e12:
            return lo
    for _ in range(200):
        if hi - lo <= 1e-12 * hi:
            break
        mid = 0.5 * (lo + hi)
        if f(mid) <= target:
            lo = mid
        else:
            hi = mid
    return lo


def suggest_M_bar(plant, margin: float = 0.02, n_samples: int = 1000, seed: int | None = 0,
                  bounds=None, measure: str = "norm") -> MbarSuggestion:
    """A diagonal ``M_bar`` meeting the TDE condition with a margin on sampled configurations.

    Rule: first the most robust diagonal,

    .. math:: d^* = \\arg\\min_{d > 0} \\max_q \\lVert I - M(q)^{-1} \\mathrm{diag}(d) \\rVert,

    a convex problem (for the 2-norm a maximum of norms of functions affine in ``d``; for the
    spectral radius a maximum of ``lambda_max - 1`` and ``1 - lambda_min`` of a symmetric matrix
    linear in ``d``), solved on the samples by the ellipsoid method. If its value meets
    ``1 - margin``, ``M_bar = s d^*`` with ``s >= 1`` the largest factor that keeps the measure at
    or below ``1 - margin``: a larger ``M_bar`` gives the controller more authority, the margin
    keeps it away from the stability boundary. Otherwise ``M_bar = d^*``, the best any diagonal
    can do on these samples, with ``ok=False``.

    Seven-joint arms reach only small margins (see the module notes): the best diagonal of the
    Panda or the iiwa over their whole joint ranges measures about 0.99, so the default margin
    is small; restricting ``bounds`` to the region the task visits helps.

    Args:
        plant: any plant with ``n`` and ``mass_matrix(q)``.
        margin: required distance below 1, in (0, 1).
        n_samples: number of configurations, drawn uniformly inside the joint limits.
        seed: seed of the ``numpy.random.Generator`` (None: fresh entropy).
        bounds: per-joint sampling range [rad], shape (n, 2) (default: the joint limits).
        measure: ``"norm"`` (the 2-norm) or ``"spectral"`` (the spectral radius).

    Returns:
        A :class:`MbarSuggestion` (``M_bar`` vector, achieved ``value``, ...).
    """
    margin = v.check_number("suggest_M_bar", "margin", margin, lo=0.0, hi=1.0, lo_open=True,
                            hi_open=True)
    measure = v.check_choice("suggest_M_bar", "measure", measure, MEASURES)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    Ms = _mass_stack(plant, samples)
    stack = _Stack(Ms, measure)
    target = 1.0 - margin
    d = _best_profile(stack, Ms)
    best = float(np.max(stack.values(np.diag(d))))
    scale = _largest_scale(stack, d, target) if best <= target else 1.0
    M_bar = scale * d
    cond = _result(stack.values(np.diag(M_bar)), samples, np.diag(M_bar), measure)
    M_bar.setflags(write=False)
    d.setflags(write=False)
    return MbarSuggestion(M_bar=M_bar, value=cond.value, target=target, best=best,
                          ok=bool(cond.value <= target), profile=d, scale=float(scale),
                          condition=cond)
