"""The stability condition of time delay estimation (TDE) and a rule to choose ``M_bar``.

TDC replaces the unknown dynamics by their value one delay ago, which is stable when the
constant inertia estimate ``M_bar`` satisfies

.. math:: \\lVert I - M(q)^{-1} \\bar M \\rVert_2 < 1

for every configuration ``q`` the arm visits. :func:`tde_condition` evaluates the left-hand side
on configurations sampled inside the joint limits; :func:`suggest_M_bar` picks a diagonal
``M_bar`` that meets the condition with a margin on those samples. Both work with any plant that
has ``mass_matrix(q)`` (the analytic :class:`~tdcontrol.plants.two_link.TwoLinkArm` as well as
:class:`~tdcontrol.plants.mujoco.MujocoPlant`).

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
           "sample_configurations"]

#: Range [rad] sampled for joints without limits (one full turn: ``M`` is periodic in a hinge).
UNLIMITED_RANGE = (-math.pi, math.pi)


@dataclass(frozen=True)
class TDECondition:
    """The TDE stability measure over sampled configurations.

    Attributes:
        value: ``max_q ||I - M(q)^-1 M_bar||_2`` over the samples (must be < 1).
        q_worst: the sample where the maximum is reached [rad], shape (n,).
        values: the measure at every sample, shape (n_samples,).
        samples: the sampled configurations [rad], shape (n_samples, n).
        M_bar: the ``M_bar`` evaluated [kg m^2], shape (n, n).
    """

    value: float
    q_worst: np.ndarray
    values: np.ndarray
    samples: np.ndarray
    M_bar: np.ndarray

    @property
    def ok(self) -> bool:
        """Whether the condition holds on every sample (``value < 1``)."""
        return self.value < 1.0

    def __float__(self) -> float:
        return self.value


@dataclass(frozen=True)
class MbarSuggestion:
    """A diagonal ``M_bar`` from :func:`suggest_M_bar`.

    Attributes:
        M_bar: the diagonal [kg m^2], shape (n,).
        value: its TDE measure ``max_q ||I - M^-1 M_bar||_2`` over the samples.
        target: the value aimed at, ``1 - margin``.
        ok: whether ``value <= target``.
        profile: the per-joint shape ``d`` with ``M_bar = scale * d`` [kg m^2], shape (n,).
        scale: the chosen factor.
        rule: ``"diagonal"`` (``d_i = min_q M_ii(q)``) or ``"eigenvalue"`` (``d_i =
            min_q lambda_min(M(q))`` for all ``i``).
        condition: the full :class:`TDECondition` of the suggestion.
    """

    M_bar: np.ndarray
    value: float
    target: float
    ok: bool
    profile: np.ndarray
    scale: float
    rule: str
    condition: TDECondition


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


def _inverse_masses(plant, samples: np.ndarray) -> np.ndarray:
    Ms = np.stack([np.asarray(plant.mass_matrix(q), dtype=float) for q in samples])
    return np.linalg.inv(Ms)


def _measure(Minv: np.ndarray, M_bar: np.ndarray) -> np.ndarray:
    eye = np.eye(M_bar.shape[0])
    return np.linalg.norm(eye - Minv @ M_bar, ord=2, axis=(1, 2))


def _result(values, samples, M_bar) -> TDECondition:
    k = int(np.argmax(values))
    for a in (values, samples):
        a.setflags(write=False)
    return TDECondition(value=float(values[k]), q_worst=samples[k].copy(), values=values,
                        samples=samples, M_bar=M_bar)


def tde_condition(plant, M_bar, n_samples: int = 1000, seed: int | None = 0,
                  bounds=None) -> TDECondition:
    """``max_q ||I - M(q)^-1 M_bar||_2`` over configurations sampled in the joint limits.

    TDE is stable when this is below 1.

    Args:
        plant: any plant with ``n`` and ``mass_matrix(q)``.
        M_bar: a positive scalar, per-joint vector or SPD matrix [kg m^2].
        n_samples: number of configurations, drawn uniformly.
        seed: seed of the ``numpy.random.Generator`` (None: fresh entropy).
        bounds: per-joint sampling range [rad], shape (n, 2) (default: the plant's
            ``joint_limits``, ``[-pi, pi]`` where unlimited or unknown).

    Returns:
        A :class:`TDECondition` (``float(result)`` is the maximum).
    """
    M_bar = v.check_mass_matrix("tde_condition", "M_bar", M_bar, plant.n)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    Minv = _inverse_masses(plant, samples)
    return _result(_measure(Minv, M_bar), samples, M_bar)


def _largest_feasible_scale(Minv, d, target) -> tuple[float, float]:
    """The largest ``s`` with ``f(s) = max_q ||I - s M^-1 diag(d)||_2 <= target``.

    ``f`` is a maximum of norms of functions affine in ``s``, hence convex, with ``f(0) = 1``; so
    the feasible set is an interval and its right end is found by bisection after locating the
    minimum by golden-section search. Returns ``(s, f(s))``; when nothing is feasible, the
    minimiser and its value.
    """
    D = np.diag(d)

    def f(s):
        return float(np.max(_measure(Minv, s * D)))

    # Upper bracket: f grows without bound, so double until it exceeds 1.
    hi = 1.0
    while f(hi) <= 1.0 and hi < 1e12:
        hi *= 2.0
    # Golden-section search of the convex f on [0, hi].
    a, b = 0.0, hi
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, e = b - g * (b - a), a + g * (b - a)
    fc, fe = f(c), f(e)
    for _ in range(100):
        if b - a <= 1e-10 * hi:
            break
        if fc <= fe:
            b, e, fe = e, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, e, fe
            e = a + g * (b - a)
            fe = f(e)
    s_min = 0.5 * (a + b)
    f_min = f(s_min)
    if f_min > target:
        return s_min, f_min
    # Right end of the feasible interval.
    lo, up = s_min, hi
    for _ in range(100):
        mid = 0.5 * (lo + up)
        if f(mid) <= target:
            lo = mid
        else:
            up = mid
        if up - lo <= 1e-12 * max(1.0, up):
            break
    return lo, f(lo)


def suggest_M_bar(plant, margin: float = 0.2, n_samples: int = 1000, seed: int | None = 0,
                  bounds=None) -> MbarSuggestion:
    """A diagonal ``M_bar`` meeting the TDE condition with a margin on sampled configurations.

    Rule: ``M_bar = s * d`` with the per-joint profile ``d_i = min_q M_ii(q)`` (the smallest
    inertia each joint sees over the samples) and ``s`` the **largest** factor with
    ``max_q ||I - M(q)^-1 M_bar||_2 <= 1 - margin``. Largest, because a bigger ``M_bar`` gives
    the controller more authority (faster rejection of the TDE error); the margin keeps it away
    from the stability boundary. That measure is convex in ``s`` and equals 1 at ``s = 0``, so the
    admissible factors form an interval and its right end is found by bisection.

    For some arms no scale of the diagonal profile satisfies the condition (in the 2-norm,
    ``I - M^-1 D`` can have norm above 1 for every small ``s`` when ``M^-1 D`` is far from
    symmetric). Then the profile falls back to the scalar ``d_i = min_q lambda_min(M(q))``, for
    which ``I - s M^-1`` is symmetric with eigenvalues ``1 - s / lambda``: the condition holds
    for ``0 < s < 2`` and the margin is reachable unless the spread of the eigenvalues of ``M``
    over the samples is too large, in which case the best value found is returned with
    ``ok=False``.

    Args:
        plant: any plant with ``n`` and ``mass_matrix(q)``.
        margin: required distance below 1, in (0, 1).
        n_samples: number of configurations, drawn uniformly inside the joint limits.
        seed: seed of the ``numpy.random.Generator`` (None: fresh entropy).
        bounds: per-joint sampling range [rad], shape (n, 2) (default: the joint limits).

    Returns:
        A :class:`MbarSuggestion` (``M_bar`` vector, achieved ``value``, ...).
    """
    margin = v.check_number("suggest_M_bar", "margin", margin, lo=0.0, hi=1.0, lo_open=True,
                            hi_open=True)
    samples = sample_configurations(plant, n_samples, seed, bounds)
    Ms = np.stack([np.asarray(plant.mass_matrix(q), dtype=float) for q in samples])
    Minv = np.linalg.inv(Ms)
    target = 1.0 - margin
    best = None
    profiles = (
        ("diagonal", np.min(np.diagonal(Ms, axis1=1, axis2=2), axis=0)),
        ("eigenvalue", np.full(plant.n, float(np.min(np.linalg.eigvalsh(Ms))))),
    )
    for rule, d in profiles:
        s, value = _largest_feasible_scale(Minv, d, target)
        cand = (value <= target, rule, d, s, value)
        if cand[0]:
            best = cand
            break
        if best is None or value < best[4]:
            best = cand
    ok, rule, d, s, _ = best
    M_bar = s * d
    cond = _result(_measure(Minv, np.diag(M_bar)), samples, np.diag(M_bar))
    M_bar.setflags(write=False)
    d.setflags(write=False)
    return MbarSuggestion(M_bar=M_bar, value=cond.value, target=target,
                          ok=bool(cond.value <= target), profile=d, scale=float(s), rule=rule,
                          condition=cond)
