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

**The sampled loop.** In discrete time the TDE of eq. (4) with ``L = dt`` makes the acceleration
error ``eps_k = ddq_k - u_k`` (``u`` the commanded acceleration, the bracket of eq. (6) or (11))
obey

.. math:: \\varepsilon_k = (I - M(q)^{-1} \\bar M)\\,\\varepsilon_{k-1} + (\\text{change of } u
          \\text{ and of the dynamics over one sample}),

so its poles are ``lambda_i = 1 - mu_i`` with ``mu_i`` the eigenvalues of ``M^-1 M_bar``
(:func:`acceleration_poles`). A pole near +1 (``M_bar`` much below ``M``) is a slow, smooth
lag; a pole near -1 (``M_bar`` near ``2 M``) flips the sign of the error every sample: the loop
chatters, at the torque limits if it has any, while the continuous measure above still reads
"below 1". Noise on the measured acceleration reaches ``eps`` through ``1 / (1 - lambda z^-1)``,
whose gain at the Nyquist frequency is ``1 / (1 + lambda)``. :func:`suggest_M_bar` therefore
chooses for the sampled loop: it weights the negative poles (default weight 2) so that none
goes below ``-max_negative_pole = -0.5`` (Nyquist noise gain at most 2), and makes the slowest
positive pole as fast as that allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _validate as v
from .errors import ParameterError

__all__ = ["TDECondition", "MbarSuggestion", "tde_condition", "suggest_M_bar",
           "acceleration_poles", "sample_configurations", "MEASURES", "MAX_NEGATIVE_POLE"]

#: Range [rad] sampled for joints without limits (one full turn: ``M`` is periodic in a hinge).
UNLIMITED_RANGE = (-math.pi, math.pi)

#: The stability measures :func:`tde_condition` can evaluate.
MEASURES = ("norm", "spectral")

#: Lowest acceleration-error pole :func:`suggest_M_bar` accepts (see the module notes).
MAX_NEGATIVE_POLE = 0.5
#: What :func:`suggest_M_bar` minimises: the sampled-loop poles, or the 2-norm (both guarded).
CRITERIA = ("poles", "norm")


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

    def __repr__(self) -> str:
        return (f"MbarSuggestion(M_bar={np.round(self.M_bar, 4).tolist()}, "
                f"poles=({self.poles[0]:.3f}, {self.poles[1]:.3f}), "
                f"worst_pole={self.worst_pole:.4g}, ok={self.ok})")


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
        mu = np.linalg.eigvalsh(S)
        c = self.weight
        vals = np.maximum(c * (mu[:, -1] - 1.0), 1.0 - mu[:, 0])
        k = int(np.argmax(vals))
        # d mu / d d_i = (L^-T x)_i^2 for the unit eigenvector x of mu.
        w, X = np.linalg.eigh(S[k])
        top = c * (w[-1] - 1.0) >= 1.0 - w[0]
        z = W[k].T @ X[:, -1 if top else 0]
        return vals, k, (c * z * z) if top else -(z * z)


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


def acceleration_poles(plant, M_bar, n_samples: int = 1000, seed: int | None = 0,
                       bounds=None) -> tuple[float, float]:
    """The lowest and highest pole ``1 - mu`` of the sampled acceleration error over
    configurations drawn in the joint limits (module notes; ``mu`` the eigenvalues of
    ``M(q)^-1 M_bar``). Stable when both lie in (-1, 1); chattering when the lowest nears -1.

    Args:
        plant, M_bar, n_samples, seed, bounds: as for :func:`tde_condition`.

    Returns:
        ``(lowest, highest)``.
    """
    M_bar = v.check_mass_matrix("acceleration_poles", "M_bar", M_bar, plant.n)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    mu = _Stack(_mass_stack(plant, samples), "spectral").eigenvalues(M_bar)
    return float(1.0 - mu[:, -1].max()), float(1.0 - mu[:, 0].min())


def suggest_M_bar(plant, margin: float = 0.02, n_samples: int = 1000, seed: int | None = 0,
                  bounds=None, measure: str = "norm",
                  max_negative_pole: float = MAX_NEGATIVE_POLE,
                  criterion: str = "poles") -> MbarSuggestion:
    """A diagonal ``M_bar`` for the sampled loop: acceleration-error poles kept inside
    ``[-max_negative_pole, 1 - margin]`` on sampled configurations (module notes).

    Rule: with ``mu_i(q)`` the eigenvalues of ``M(q)^-1 diag(d)`` and ``c = 1 /
    max_negative_pole``, ``criterion="poles"`` (default) minimises the sampled-loop poles,

    .. math:: d^* = \\arg\\min_{d > 0} \\max_q \\max\\big(1 - \\mu_{min}(q),\\
              c\\,(\\mu_{max}(q) - 1)\\big),

    and ``criterion="norm"`` the paper's 2-norm with the same guard,
    ``max_q max(||I - M^-1 diag(d)||_2, c (mu_max - 1))``. Both are convex (``mu_max`` is
    convex and ``mu_min`` concave in ``d``; the norm is that of a function affine in ``d``) and
    are solved on the samples by the ellipsoid method. The guard term is below 1 at the optimum
    (a small enough ``d`` gets there), so every pole of ``d*`` is above ``-max_negative_pole``:
    the choice never approaches ``2 M``, where the loop chatters. ``ok`` says whether the
    highest pole meets ``1 - margin``. On an arm whose inertia barely varies ``d*`` is ``M``
    itself (poles near 0: the TDE is exact after one sample).

    Which criterion tracks better depends on the arm and the rate (``benchmarks/
    design_table.py``): at 200 Hz and 50 Hz the poles do on the Panda, the UR5, gymnasium's
    Pusher and the two-link arm; the 2-norm also bounds the transient growth of the recursion
    while ``q`` moves (``I - M^-1 M_bar`` of a coupled arm is far from normal), and at 1 kHz
    with a doubled bandwidth it tracked the Panda scenario several times better.

    Args:
        plant: any plant with ``n`` and ``mass_matrix(q)``.
        margin: required distance of the highest pole below 1, in (0, 1).
        n_samples: number of configurations, drawn uniformly inside the joint limits.
        seed: seed of the ``numpy.random.Generator`` (None: fresh entropy).
        bounds: per-joint sampling range [rad], shape (n, 2) (default: the joint limits).
        measure: ``"norm"`` or ``"spectral"``: the continuous-time measure reported in
            ``value`` and ``condition`` (it does not change the choice).
        max_negative_pole: the lowest pole accepted is ``-max_negative_pole``, in (0, 1).
        criterion: ``"poles"`` or ``"norm"`` (above).

    Returns:
        A :class:`MbarSuggestion` (``M_bar``, the pole range, the predicted worst pole, ...).
    """
    own = "suggest_M_bar"
    margin = v.check_number(own, "margin", margin, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    max_neg = v.check_number(own, "max_negative_pole", max_negative_pole, lo=0.0, hi=1.0,
                             lo_open=True, hi_open=True)
    measure = v.check_choice(own, "measure", measure, MEASURES)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    Ms = _mass_stack(plant, samples)
    criterion = v.check_choice(own, "criterion", criterion, CRITERIA)
    objective = (_Stack(Ms, "spectral", weight=1.0 / max_neg) if criterion == "poles"
                 else _GuardedNorm(Ms, 1.0 / max_neg))
    d = _best_profile(objective, Ms)
    mu = _Stack(Ms, "spectral").eigenvalues(np.diag(d))
    lowest, highest = float(1.0 - mu[:, -1].max()), float(1.0 - mu[:, 0].min())
    target = 1.0 - margin
    cond = _result(_Stack(Ms, measure).values(np.diag(d)), samples, np.diag(d), measure)
    d.setflags(write=False)
    sample_poles = (1.0 - mu)[:, ::-1]
    sample_poles.setflags(write=False)
    return MbarSuggestion(M_bar=d, poles=(lowest, highest), sample_poles=sample_poles,
                          worst_pole=max(abs(lowest), abs(highest)), target=target,
                          max_negative_pole=max_neg,
                          ok=bool(highest <= target and lowest >= -max_neg - 1e-12),
                          value=cond.value, condition=cond)
