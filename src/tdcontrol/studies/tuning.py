"""Tuning the controllers with Optuna studies (:func:`optimize`); the paper's Remark 1
procedure lives in :mod:`~tdcontrol.studies.remark1` and is re-exported here
(:func:`remark1`, the scan rules, :class:`StepSweep`), as are the measures both share
(:mod:`~tdcontrol.studies._tuning_common`: :func:`objective_value`, :func:`chatter_value`,
:func:`run_config`, :func:`write_run_config`).

Both run their simulations through the one runner of the project
(:func:`tdcontrol.runner.run_chunk`), in this process or on a Dask cluster.

**Performance** is a named objective of one run, merged over the joints by
:func:`tdcontrol.runner.combined_metric`. The default, ``"rmse"``, is the root mean square of the
tracking error over both joints and every sample, ``sqrt((RMSE_1^2 + RMSE_2^2) / 2)`` [rad]; any
name of :data:`OBJECTIVES` may replace it. A run that diverges has an infinite objective.
The **chattering** measure is the torque's total variation summed over the joints [N m]
(:func:`tdcontrol.metrics.torque_total_variation`): it grows with every switch of the torque.


Optuna (:func:`optimize`)
-------------------------

The controller's parameters are searched within :data:`SEARCH_SPACE` (``K_max`` is sampled as
``K_min + K_extra``, so ``K_min <= K_max`` always holds) for the lowest **robust objective**
over ``mc_runs`` Monte Carlo draws of the scenario (:func:`tdcontrol.studies.sweep.draw_scenarios`:
disturbance amplitude and phase, payload ``m2`` +-20 %, noise seed), the same draws for every
trial so that trials compare on equal terms::

    J = mean_i(RMSE_i) + kappa * std_i(RMSE_i)        (population std over the draws)

and optionally, as a second objective, the mean torque total variation (a Pareto front), or
as a constraint, a ceiling ``max_tv`` on it: the RMSE alone rewards gains whose torque
switches at the sample rate, so a study without either finds them. The
study lives in Optuna's storage (a SQLite file in the output directory unless a database URL is
given), so a rerun continues it and several machines can share it. Its first trial is the
starting point (:func:`start_label` says which: the paper's parameters, a controller's default
gains, or a robot scenario's own gains), so the improvement over it is on record.

**Robot scenarios.** On a robot scenario the first trial is the scenario's gains
(:func:`tdcontrol.cases.scenarios.scenario_gains`) and ``M_bar`` the scenario's (not searched).
The model-free comparison baselines ``pid`` and ``tde-sta`` (``docs/baselines.md``) are tuned
there too, in the coordinates their scenario gains are stated in: PID's torque gains ``Kp``,
``Ki``, ``Kd`` per unit inertia (the run multiplies them by each joint's inertia, the nominal
model's ``M_ii`` at the start of the reference, as :func:`~tdcontrol.cases.scenarios.
run_scenario` multiplies its defaults: :func:`gain_scale`), and each baseline's ranges are
those of :data:`SEARCH_SPACE` moved to be centred (geometrically) on the scenario's default
gains, as wide in decades (:func:`search_space`). The reported ``best_params`` are the gains a
run takes (per joint for PID), so ``robots.run(case, controller, **best_params)`` runs them.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from ..cases import catalogue, paper, scenarios, task_space
from ..controllers import gains_for_dt, registry
from ..controllers.gains import PAPER_DT
from ..errors import MissingDependency, ParameterError, StorageError
from . import distributed, runner, sweep
from . import optuna_storage as ostore
from ._tuning_common import (
    OBJECTIVES,
    _check_any_case,
    _target,
    _write_csv,
    chatter_value,
    objective_value,
    run_config,
    write_run_config,
)
from .remark1 import (
    CHATTER,  # noqa: F401 - re-exported, tuning.CHATTER
    DEGRADE,  # noqa: F401 - re-exported, tuning.DEGRADE
    RULES,
    Remark1Result,
    StepSweep,
    default_grids,
    remark1,
    scan_best,
    scan_chatter,
    scan_lowest,
)

__all__ = [
    "OBJECTIVES",
    "RULES",
    "SEARCH_SPACE",
    "TUNABLE",
    "StepSweep",
    "Remark1Result",
    "OptunaResult",
    "objective_value",
    "chatter_value",
    "scan_best",
    "scan_lowest",
    "scan_chatter",
    "default_grids",
    "remark1",
    "robust_objective",
    "optimize",
    "search_space",
    "gain_scale",
    "start_label",
    "run_config",
    "write_run_config",
]

#: Search ranges of :func:`optimize`: name -> (low, high, log scale). ``K_extra`` is
#: ``K_max - K_min``. Every range holds the paper's value.
SEARCH_SPACE = {
    "k": (0.01, 10.0, True), "a": (1.01, 1.99, False), "rho1": (0.1, 100.0, True),
    "rho2": (0.1, 100.0, True), "beta": (0.05, 0.95, False), "eta": (0.1, 1000.0, True),
    "Delta": (1e-5, 0.05, True), "K_min": (0.05, 50.0, True), "K_extra": (0.01, 200.0, True),
    "phi": (0.005, 0.5, True), "M_bar": (0.005, 1.0, True), "kp": (1.0, 2000.0, True),
    "kd": (0.1, 200.0, True),
    # The model-free baselines (docs/baselines.md): PID's torque gains [N m/rad],
    # [N m/(rad s)], [N m s/rad]; the super-twisting surface slope [1/s] and gains.
    "Kp": (1.0, 1e4, True), "Ki": (1.0, 1e5, True), "Kd": (0.1, 1000.0, True),
    "lam": (0.1, 1000.0, True), "k1": (0.01, 100.0, True), "k2": (0.01, 100.0, True),
}
#: The parameters :func:`optimize` tunes, per controller: the numeric gains of its law and
#: ``M_bar`` (:func:`tdcontrol.controllers.tunable_gains`), ``K_max`` searched as ``K_extra``.
TUNABLE = {name: tuple("K_extra" if g == "K_max" else g for g in registry.tunable_gains(name))
           for name in (*registry.NAMES, *registry.names(comparison=True))
           if not registry.is_model_based(name)}
#: The comparison baselines among them (docs/baselines.md): tuned on the paper's cases and on
#: the joint-space robot scenarios, there from the scenario's gains (:func:`search_space`).
BASELINES = tuple(name for name in TUNABLE if name not in registry.NAMES)


# -- Optuna -------------------------------------------------------------------------------------

def _import_optuna():
    try:
        import optuna
    except ImportError as exc:
        raise MissingDependency(
            "tuning with Optuna needs optuna, which is not installed; install it with: "
            "pip install 'tdcontrol[scale]'") from exc
    return optuna


def robust_objective(rows: Sequence[Mapping], kappa: float = 1.0,
                     objective: str = "rmse") -> dict:
    """The robust objective of one trial from its Monte Carlo rows.

    .. math::

        J = \\operatorname{mean}_i f_i + \\kappa \\operatorname{std}_i f_i

    with ``f_i`` the objective of draw ``i`` and the population standard deviation. Infinite
    when any draw did not finish (a controller that diverges on a plausible scenario is not
    robust).

    Returns:
        ``{"J", "mean", "std", "tv_mean", "n_failed"}``; ``tv_mean`` is the mean torque total
        variation [N m] (the second objective).
    """
    kappa = v.check_number("robust_objective", "kappa", kappa, lo=0.0)
    f = np.array([objective_value(r, objective) for r in rows])
    tv = np.array([chatter_value(r) for r in rows])
    failed = int(np.sum(~np.isfinite(f)))
    if failed or f.size == 0:
        return {"J": math.inf, "mean": math.inf, "std": math.inf, "tv_mean": math.inf,
                "n_failed": failed}
    mean, std = float(np.mean(f)), float(np.std(f))
    return {"J": mean + kappa * std, "mean": mean, "std": std, "tv_mean": float(np.mean(tv)),
            "n_failed": 0}


def _is_robot(case: int | str) -> bool:
    return isinstance(case, str) and case in catalogue.available(tag="robot")


def _is_joint_scenario(case: int | str) -> bool:
    """A robot scenario in joint space (:data:`tdcontrol.cases.scenarios.SCENARIO_SPECS`), where
    :func:`~tdcontrol.cases.scenarios.run_scenario` runs the comparison baselines by name."""
    return isinstance(case, str) and case in scenarios.SCENARIO_SPECS


def _controllers_of(case: str) -> tuple[str, ...]:
    """The controllers :func:`optimize` tunes on catalogue case ``case``: the case's own of
    :data:`TUNABLE`, and on a joint-space robot scenario the baselines too."""
    own = [c for c in catalogue.controllers(case) if c in TUNABLE]
    if _is_joint_scenario(case):
        own += [c for c in BASELINES if c not in own]
    return tuple(own)


def start_label(case: int | str = 1, controller: str = "antsm") -> str:
    """What the first trial of :func:`optimize` is, as the reports name it: ``"paper's
    parameters"`` (the paper's laws on its cases), ``"default gains"`` (``tdc`` and the
    baselines on the paper's cases: ``gains_for_dt`` at 1 ms, docs/baselines.md) or
    ``"scenario's gains"`` (a robot scenario's own, :func:`tdcontrol.cases.scenarios.
    scenario_gains`)."""
    if _is_robot(case):
        return "scenario's gains"
    if controller == "tdc" or controller in BASELINES:
        return "default gains"
    return "paper's parameters"


def _tuned_names(controller: str, case: int | str = 1) -> tuple[str, ...]:
    """What :func:`optimize` searches: :data:`TUNABLE`, but ``M_bar`` on a robot (its
    scenario chooses a per-joint ``M_bar``, :func:`tdcontrol.cases.scenarios.scenario_M_bar`)."""
    names = TUNABLE[controller]
    return tuple(n for n in names if n != "M_bar") if _is_robot(case) else names


def _start_point(controller: str, case: int | str = 1) -> dict:
    """The case's own parameters in the coordinates of the search (``K_extra``; per unit
    inertia for the gains of :func:`gain_scale`): the paper's, or on a robot scenario its
    rescaled gains (:func:`tdcontrol.cases.scenarios.scenario_gains`; ``panda-circle`` those
    of its base scenario)."""
    if _is_robot(case):
        base_name = case if case in scenarios.SCENARIO_SPECS else task_space.BASE_SCENARIO
        base = scenarios.scenario_gains(base_name, controller)
        if "K_max" in base:
            base["K_extra"] = base["K_max"] - base["K_min"]
        return {name: float(base[name]) for name in _tuned_names(controller, case)}
    if controller == "tdc" or controller in BASELINES:
        # The defaults at the paper's 1 ms (the constructors' gains follow dt), and the
        # paper's M_bar for the laws with a TDE.
        base = {**gains_for_dt(controller, PAPER_DT), "M_bar": paper.PAPER_GAINS["M_bar"]}
    else:
        base = dict(paper.PAPER_GAINS)
        base["K_extra"] = base["K_max"] - base["K_min"]
    return {name: float(base[name]) for name in TUNABLE[controller]}


def _to_gains(point: Mapping, scale: Mapping | None = None) -> dict:
    """Controller gains from a point of the search: ``K_max = K_min + K_extra``, and a gain
    searched per unit inertia times its per-joint inertia ``scale[name]`` [kg m^2] (a list
    per joint, as :func:`~tdcontrol.cases.scenarios.run_scenario` scales its defaults)."""
    gains = {}
    for key, val in point.items():
        if key == "K_extra":
            gains["K_max"] = point["K_min"] + val
        elif scale and key in scale:
            gains[key] = (np.asarray(val, dtype=float) * scale[key]).tolist()
        else:
            gains[key] = val
    return gains


def gain_scale(case: int | str = 1, controller: str = "antsm") -> dict:
    """The per-joint inertia [kg m^2] each gain that :func:`optimize` searches per unit
    inertia is multiplied by in the runs: on a joint-space robot scenario, the torque gains a
    baseline states for a joint of unit inertia (``pid``'s ``Kp``, ``Ki``, ``Kd``: the
    scenario's nominal ``M_ii`` at the start of the reference, the inertia
    :func:`~tdcontrol.cases.scenarios.run_scenario` multiplies their defaults by); empty for
    every other gain, controller and case. Loads the robot (MuJoCo) when there is one.

    Returns:
        ``{gain: array of shape (n,)}``.

    Raises:
        ParameterError: an unknown case or a controller :func:`optimize` does not tune there.
    """
    case, controller = _check_case_controller("gain_scale", case, controller)
    if not _is_joint_scenario(case):
        return {}
    tuned = _tuned_names(controller, case)
    return {k: val for k, val in scenarios.unit_inertia_scale(case, controller).items()
            if k in tuned}


def search_space(case: int | str = 1, controller: str = "antsm",
                 space: Mapping | None = None) -> dict:
    """The ranges :func:`optimize` searches for ``controller`` on ``case``, in the coordinates
    of the search: ``{name: (low, high, log)}`` for each parameter it tunes (``K_extra`` for
    ``K_max``; per unit inertia for the gains of :func:`gain_scale`).

    They are :data:`SEARCH_SPACE` with the replacements of ``space``; for a baseline on a
    joint-space robot scenario each range not replaced is moved to be centred on the
    scenario's default gain (geometrically on a log scale: ``low * high = start^2``) and kept
    as wide (the same number of decades), so that it follows the scenario (its time scale and,
    through :func:`gain_scale`, its inertias) rather than the two-link arm.

    Raises:
        ParameterError: an unknown case, controller or parameter of ``space``, or a range that
            is not ``(low, high, log)`` with ``low < high``.
    """
    own = "search_space"
    case, controller = _check_case_controller(own, case, controller)
    rng_space = _centred_space(case, controller, _check_space(own, space), space)
    return {name: rng_space[name] for name in _tuned_names(controller, case)}


def _centred_space(case, controller: str, rng_space: dict, space: Mapping | None) -> dict:
    """``rng_space`` with a robot baseline's ranges not given in ``space`` centred on the
    scenario's gains (:func:`search_space`)."""
    if controller not in BASELINES or not _is_joint_scenario(case):
        return rng_space
    out = dict(rng_space)
    start = _start_point(controller, case)
    for name in _tuned_names(controller, case):
        if space is not None and name in space:
            continue
        lo, hi, log_scale = SEARCH_SPACE[name]
        if log_scale:
            half = math.sqrt(hi / lo)
            out[name] = (start[name] / half, start[name] * half, True)
        else:
            half = 0.5 * (hi - lo)
            out[name] = (start[name] - half, start[name] + half, False)
    return out


def _check_case_controller(own: str, case, controller) -> tuple:
    """The case (:func:`_check_any_case`) and a controller :func:`optimize` tunes on it."""
    case = _check_any_case(own, case)
    controller = v.check_choice(own, "controller", controller, tuple(TUNABLE))
    if isinstance(case, str):
        v.check_choice(f"{own}(case={case!r})", "controller", controller,
                       _controllers_of(case))
    return case, controller


@dataclass(frozen=True)
class OptunaResult:
    """The outcome of :func:`optimize`.

    Attributes:
        study_name, storage: where the study lives. n_trials: its completed trials.
        start: the robust objective(s) of the first trial (the paper's parameters, default
            or scenario's gains: :func:`start_label`).
        best: the objective(s) of the best trial (lowest ``J``; on the Pareto front when
            multi-objective). best_params: its controller gains (``K_max`` resolved).
        best_number: its trial number. best_feasible: False when no trial met ``max_tv``.
        start_tv, best_tv: their mean torque total variation [N m].
        files: what was written (name -> path). wall_time: [s].
    """

    study_name: str
    storage: str
    n_trials: int
    start: tuple
    best: tuple
    best_params: dict
    best_number: int
    best_feasible: bool = True
    start_tv: float = math.nan
    best_tv: float = math.nan
    files: dict = field(default_factory=dict)
    wall_time: float = 0.0


def _study_settings(case, controller, mc_runs, mc_seed, kappa, objective, multi, duration,
                    space, max_tv) -> dict:
    return {"case": case, "controller": controller, "mc_runs": mc_runs, "mc_seed": mc_seed,
            "kappa": kappa, "objective": objective, "multi_objective": multi,
            "duration": duration, "space": {k: list(space[k]) for k in TUNABLE[controller]},
            "max_tv": max_tv}


def _tv_violation(tv_mean: float, max_tv: float) -> float:
    """Constraint value ``tv_mean - max_tv`` (feasible when <= 0). Optuna accepts no NaN and
    an unfinished trial (infinite TV) is as infeasible as a finite value can say."""
    return min(tv_mean - max_tv, 1e300) if math.isfinite(tv_mean) else 1e300


class _TVConstraint:
    """The constraint for Optuna releases without ``Trial.set_constraint`` (a class, not a
    closure, so that it pickles)."""

    def __init__(self, max_tv: float):
        self.max_tv = max_tv

    def __call__(self, trial) -> list[float]:
        return [_tv_violation(trial.user_attrs.get("tv_mean", math.inf), self.max_tv)]


def _sampler(optuna, seed: int, max_tv):
    # Optuna >= 5 reads constraints set on the trial; older releases need constraints_func.
    legacy = max_tv is not None and not hasattr(optuna.trial.Trial, "set_constraint")
    return optuna.samplers.TPESampler(
        seed=seed, constraints_func=_TVConstraint(max_tv) if legacy else None)


def optimize(case: int = 1, *, controller: str = "antsm", trials: int = 50, mc_runs: int = 8,
             kappa: float = 1.0, mc_seed: int = 0, objective: str = "rmse",
             multi_objective: bool = False, storage: str | None = None,
             study_name: str | None = None, out=None, duration: float | None = None,
             seed: int = 0, space: Mapping | None = None, max_tv: float | None = None,
             scheduler: str | None = None,
             n_workers: int | None = None, client=None,
             log: Callable[[str], None] | None = None,
             progress: Callable[[str, int, int, str], None] | None = None) -> OptunaResult:
    """Tune a controller with Optuna for the robust objective (module docstring).

    Args:
        case: the paper's case (1, 2, 3), or a case name of the catalogue
            (:func:`tdcontrol.cases.available`), robot scenarios included: there the first
            trial is the scenario's own gains and ``M_bar`` is the scenario's (not searched),
            and the draws are those that apply (no ``m2`` payload draw on a robot).
        controller: a model-free controller of :data:`TUNABLE`: ``"antsm"``, ``"cntsm"``,
            ``"ntsm"``, ``"tdc"``, or the baselines ``"pid"`` and ``"tde-sta"`` (on the
            paper's cases and the joint-space robot scenarios, there from the scenario's
            gains and within ranges centred on them: :func:`search_space`).
        trials: trials to run now (a rerun adds to the study).
        mc_runs: Monte Carlo draws per trial (one batch of runs). mc_seed: their base seed,
            the same for every trial.
        kappa: weight of the standard deviation in ``J`` (>= 0).
        objective: per-run performance, one of :data:`OBJECTIVES`.
        multi_objective: add the mean torque total variation as a second objective.
        storage: an Optuna storage URL (``sqlite:///file.db``, ``postgresql://...``); default
            a SQLite file ``optuna.db`` in ``out``.
        study_name: default ``"case<case>-<controller>"`` (``"<name>-<controller>"`` for a
            catalogue name; plus ``"-mo"`` when multi-objective). A study records its
            settings; continuing it with other settings raises.
        out: directory for the default storage, ``trials.csv``, the plot and the best
            parameters as a run file (``optuna.toml``; for a catalogue name, which a run file
            cannot name, ``best.json``); default ``tune-optuna-case<case>``
            (``tune-optuna-<name>``).
        duration: shorten every run [s]. seed: seed of the sampler (TPE).
        space: replacements for ranges of :data:`SEARCH_SPACE` (name -> (low, high, log)), in
            the coordinates of the search (:func:`search_space`: per unit inertia for PID's
            gains on a robot scenario).
        max_tv: a ceiling [N m] on the mean torque total variation: trials above it are
            infeasible (Optuna's constraint), the best trial is the best feasible one.
        scheduler, n_workers, client: run on Dask, as many trials at once as the cluster has
            threads (each trial one task); default in-process, one trial at a time.
        log: called with a line of text per trial.
        progress: called as ``progress("tune", done, trials, label)`` after each trial of
            this call is told (a progress display; ``done`` counts this call's trials).

    Returns:
        An :class:`OptunaResult`.

    Raises:
        MissingDependency: Optuna (or Dask, when asked for) is not installed.
        ParameterError: a bad argument, or a study of that name with other settings.
    """
    t0 = time.perf_counter()
    own = "optimize"
    optuna = _import_optuna()
    case, controller = _check_case_controller(own, case, controller)
    trials, mc_runs, mc_seed, kappa, objective, multi, seed, duration, max_tv = _check_scalars(
        own, trials, mc_runs, mc_seed, kappa, objective, multi_objective, seed, duration, max_tv)
    rng_space, names, start, scale = _search_setup(own, case, controller, space)
    label, out = _output_dir(case, out)
    storage = _storage_url(own, storage, out)
    study_name = study_name or f"{label}-{controller}" + ("-mo" if multi else "")
    settings = _study_settings(case, controller, mc_runs, mc_seed, kappa, objective, multi,
                               duration, rng_space, max_tv)
    log = log or (lambda line: None)
    study = _open_study(optuna, storage, study_name, multi=multi, seed=seed, max_tv=max_tv,
                        settings=settings, start=start, log=log)
    runs = _TrialRuns(optuna=optuna, study=study, storage=storage, names=names,
                      space=rng_space, scale=scale,
                      scenarios=sweep.draw_scenarios(mc_runs, mc_seed,
                                                     draws=sweep._case_draws(case)),
                      fixed={} if duration is None else {"duration": duration}, case=case,
                      controller=controller, kappa=kappa, objective=objective, multi=multi,
                      max_tv=max_tv, log=log, progress=progress)

    with _target(scheduler, n_workers, client) as cl, _outputs_on_failure(
            lambda: _write_optuna(optuna, study, _optuna_result(
                optuna, study, storage, multi, names, max_tv, scale), out, case, controller,
                multi, settings)):
        runs.run(cl, trials)

    result = _optuna_result(optuna, study, storage, multi, names, max_tv, scale)
    files = _write_optuna(optuna, study, result, out, case, controller, multi, settings)
    return OptunaResult(**{**result.__dict__, "files": files,
                           "wall_time": time.perf_counter() - t0})


def _check_scalars(own: str, trials, mc_runs, mc_seed, kappa, objective, multi_objective, seed,
                   duration, max_tv) -> tuple:
    """The scalar arguments of :func:`optimize` (counts, seeds, ``kappa``, the objective(s),
    ``duration`` [s] and ``max_tv`` [N m], both of which may be None), checked in the order
    of its signature so that the first bad one is the one reported."""
    trials = v.check_int(own, "trials", trials, lo=0)
    mc_runs = v.check_int(own, "mc_runs", mc_runs, lo=1)
    mc_seed = v.check_int(own, "mc_seed", mc_seed, lo=0)
    kappa = v.check_number(own, "kappa", kappa, lo=0.0)
    objective = v.check_choice(own, "objective", objective, OBJECTIVES)
    multi = v.check_bool(own, "multi_objective", multi_objective)
    seed = v.check_int(own, "seed", seed, lo=0)
    if duration is not None:
        duration = v.check_number(own, "duration", duration, lo=0.0, lo_open=True)
    if max_tv is not None:
        max_tv = v.check_number(own, "max_tv", max_tv, lo=0.0, lo_open=True)
    return trials, mc_runs, mc_seed, kappa, objective, multi, seed, duration, max_tv


def _search_setup(own: str, case, controller: str, space: Mapping | None) -> tuple:
    """The search of ``controller`` on ``case``: its ranges (:data:`SEARCH_SPACE` with the
    replacements of ``space``, centred for a baseline on a robot scenario), the names
    searched, the first trial's point (which every range must hold) and the gains' scale
    (:func:`gain_scale`)."""
    rng_space = _centred_space(case, controller, _check_space(own, space), space)
    names = _tuned_names(controller, case)
    start = _start_point(controller, case)
    _check_start_in_space(own, names, start, rng_space)
    return rng_space, names, start, gain_scale(case, controller)


def _output_dir(case, out) -> tuple[str, Path]:
    """The case's label (``case<N>`` or the catalogue name) and the output directory, made if
    missing (default ``tune-optuna-<label>``)."""
    label = case if isinstance(case, str) else f"case{case}"
    out = Path(out) if out is not None else Path(f"tune-optuna-{label}")
    out.mkdir(parents=True, exist_ok=True)
    return label, out


def _check_space(own: str, space: Mapping | None) -> dict:
    """:data:`SEARCH_SPACE` with the replacements of ``space``, each checked."""
    rng_space = dict(SEARCH_SPACE)
    if space is None:
        return rng_space
    v.check_no_unknown(f"{own}.space", space, SEARCH_SPACE, what="parameter")
    for key, val in space.items():
        if not isinstance(val, Sequence) or len(val) != 3:
            raise ParameterError(f"{own}.space[{key!r}] must be (low, high, log), got "
                                 f"{v.fmt(val)}", owner=own, name="space", value=val)
        lo = v.check_number(own, f"space[{key!r}].low", val[0])
        hi = v.check_number(own, f"space[{key!r}].high", val[1])
        log_scale = v.check_bool(own, f"space[{key!r}].log", val[2])
        if not lo < hi or (log_scale and lo <= 0):
            raise ParameterError(f"{own}.space[{key!r}] must have low < high (low > 0 on "
                                 f"a log scale), got {v.fmt(list(val[:2]))}", owner=own,
                                 name="space", value=val)
        rng_space[key] = (lo, hi, log_scale)
    return rng_space


def _check_start_in_space(own: str, names, start: Mapping, rng_space: Mapping) -> None:
    """The first trial is the case's parameters (:func:`start_label`): every range must hold
    them."""
    for name in names:
        lo, hi, _ = rng_space[name]
        if not lo <= start[name] <= hi:
            raise ParameterError(f"{own}.space[{name!r}] must contain the first trial's value "
                                 f"{start[name]:g} (the case's own), got [{lo:g}, {hi:g}]",
                                 owner=own, name="space", value=[lo, hi])


def _storage_url(own: str, storage, out: Path) -> str:
    """The storage URL: the one given, checked, or a SQLite file in ``out``."""
    if storage is None:
        return f"sqlite:///{(out / 'optuna.db').resolve()}"
    if not isinstance(storage, str) or "://" not in storage:
        raise ParameterError(f"{own}.storage must be a database URL such as "
                             f"'sqlite:///optuna.db', got {v.fmt(storage)}", owner=own,
                             name="storage", value=storage)
    return storage


def _open_study(optuna, storage: str, study_name: str, *, multi: bool, seed: int, max_tv,
                settings: dict, start: dict, log):
    """Open (or create) the study, check that it was made with ``settings``, fail the trials
    a dead process left running, and seed the sampler (a fresh study first enqueues the
    paper's parameters)."""
    own = "optimize"
    directions = ["minimize", "minimize"] if multi else ["minimize"]
    try:
        study = ostore.open_study(optuna, storage, study_name=study_name, directions=directions,
                                  sampler=_sampler(optuna, seed, max_tv))
    except StorageError:
        raise
    except Exception as exc:  # sqlalchemy and optuna raise many kinds for a bad URL
        raise ParameterError(f"{own}: cannot open the Optuna storage "
                             f"{ostore.redact(storage)!r}: {ostore.one_line(exc, storage)}",
                             owner=own, name="storage", value=ostore.redact(storage)) from None
    _check_settings(optuna, study, storage, study_name, settings)
    orphans = ostore.fail_orphans(optuna, study, storage)
    if orphans:
        log(f"marked failed the trials {', '.join(map(str, orphans))}, left running by a "
            "tune process that no longer exists")
    existing = len(study.trials)
    if existing:
        # A different seed per continuation, so the sampler does not replay its first draws.
        study.sampler = _sampler(optuna, seed + existing, max_tv)
    else:
        # skip_if_exists: two machines starting the same study enqueue it once.
        ostore.retry(optuna, "enqueue the paper's parameters",
                     lambda: study.enqueue_trial(start, skip_if_exists=True), storage)
    return study


def _check_settings(optuna, study, storage: str, study_name: str, settings: dict) -> None:
    """Record the settings on a new study; refuse to continue one made with others."""
    wanted = json.loads(json.dumps(settings))
    recorded = study.user_attrs.get("tdcontrol")
    if recorded is None:
        ostore.retry(optuna, "record the study's settings", lambda: study.set_user_attr(
            "tdcontrol", json.loads(json.dumps(settings))), storage)
    elif recorded != wanted:
        diff = sorted(k for k in settings if recorded.get(k) != wanted[k])
        raise ParameterError(
            f"optimize: study {study_name!r} in {ostore.redact(storage)} was made with other "
            "settings "
            f"({', '.join(f'{k}: {recorded.get(k)!r}' for k in diff)}); use another study "
            "name to start a new study", owner="optimize", name="study_name", value=study_name)


@dataclass
class _TrialRuns:
    """Running the trials of one :func:`optimize` call: batches of as many trials as the
    target has threads, each trial one chunk of Monte Carlo runs. Every storage write goes
    through :func:`ostore.retry`: it waits out locks and holds interrupts until the write is
    whole."""

    optuna: object
    study: object
    storage: str
    names: tuple
    space: dict
    scale: dict
    scenarios: list
    fixed: dict
    case: int | str
    controller: str
    kappa: float
    objective: str
    multi: bool
    max_tv: float | None
    log: Callable[[str], None]
    progress: Callable[[str, int, int, str], None] | None

    def run(self, cl, trials: int) -> None:
        """Ask, run and tell ``trials`` trials on ``cl`` (None: in this process)."""
        parallel = 1 if cl is None else max(1, sum(cl.nthreads().values()))
        remaining = trials
        while remaining > 0:
            batch = []
            told = set()
            try:
                for _ in range(min(parallel, remaining)):
                    self._retry("ask for a trial", lambda b=batch: self._ask_into(b))
                results, tasks = self._run_batch(cl, batch)
                for key, _, trial in tasks:
                    self._tell(trial, results[key])
                    told.add(trial.number)
                    if self.progress is not None:
                        self.progress("tune", trials - remaining + len(told), trials,
                                      f"trial {trial.number}")
            finally:
                for trial in batch:
                    if trial.number not in told:
                        self._fail(trial)
            remaining -= len(batch)

    def _retry(self, what: str, write):
        return ostore.retry(self.optuna, what, write, self.storage)

    def _ask_into(self, batch) -> None:
        # One attempt of ostore.retry, so signals wait until the new trial is in the batch
        # (which the finally of run fails if it is not told). The storage tags it with its
        # owner as it creates it (a later run fails it if this process dies before telling it).
        batch.append(self.study.ask())

    def _specs_for(self, trial) -> list[dict]:
        """The trial's point of the search (suggesting writes it) as one run per draw."""
        point = {}
        for name in self.names:
            lo, hi, log_scale = self.space[name]
            point[name] = trial.suggest_float(name, lo, hi, log=log_scale)
        gains = _to_gains(point, self.scale)
        out_specs = []
        for i, draw in enumerate(self.scenarios):
            draw = dict(draw)
            s = draw.pop("seed")
            out_specs.append({"run": i, "mc": i, "case": self.case,
                              "controller": self.controller, "seed": s,
                              "overrides": {**self.fixed, **gains, **draw}})
        return out_specs

    def _run_batch(self, cl, batch) -> tuple[dict, list]:
        """Sample every trial of the batch and run their chunks: ``(rows by task key,
        [(key, specs, trial)])``."""
        tasks = []
        for trial in batch:
            specs = self._retry(f"sample trial {trial.number}",
                                lambda t=trial: self._specs_for(t))
            tasks.append((f"tdcontrol-trial-{trial.number}-"
                          f"{runner._digest(specs)[:12]}", specs, trial))
        if cl is None:
            results = {key: runner.run_chunk(specs) for key, specs, _ in tasks}
        else:
            results = dict(distributed.map_chunks(
                runner.run_chunk, [(k, s) for k, s, _ in tasks], client=cl))
        return results, tasks

    def _record(self, trial, r) -> None:
        for attr in ("mean", "std", "tv_mean", "n_failed"):
            trial.set_user_attr(attr, r[attr])
        if self.max_tv is not None and hasattr(trial, "set_constraint"):
            trial.set_constraint("torque_tv", _tv_violation(r["tv_mean"], self.max_tv))

    def _tell(self, trial, rows) -> None:
        """Score a trial's rows, record the parts of its objective and tell it."""
        r = robust_objective(rows, self.kappa, self.objective)
        self._retry(f"record trial {trial.number}",
                    lambda t=trial, res=r: self._record(t, res))
        values = [r["J"], r["tv_mean"]] if self.multi else r["J"]
        self._retry(f"tell trial {trial.number}",
                    lambda t=trial, val=values: self.study.tell(t, val))
        self.log(f"trial {trial.number}: J = {r['J']:.5g} (mean {r['mean']:.5g}, std "
                 f"{r['std']:.3g}, torque TV {r['tv_mean']:.4g}, failed "
                 f"{r['n_failed']}/{len(self.scenarios)})")

    def _fail(self, trial) -> None:
        """Mark a trial not told FAIL, without masking the exception on its way out (a trial
        that an interrupted tell did finish raises UpdateFinishedTrialError here)."""
        try:
            self._retry(f"mark trial {trial.number} failed", lambda: self.study.tell(
                trial, state=self.optuna.trial.TrialState.FAIL))
        except Exception:  # noqa: BLE001 - the outer exception is the one to report
            pass



@contextlib.contextmanager
def _outputs_on_failure(write):
    """Write the outputs (``trials.csv``, plots, best run file) from the storage when the
    block fails or is interrupted, so that they match the trials stored so far; a failure to
    write them (the storage may be what failed) never replaces the original exception."""
    try:
        yield
    except BaseException:
        try:
            write()
        except Exception:  # noqa: BLE001 - the original exception is the one to report
            pass
        raise


def _complete(optuna, study):
    return [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]


def _feasible(trial, max_tv) -> bool:
    return max_tv is None or trial.user_attrs.get("tv_mean", math.inf) <= max_tv


def _optuna_result(optuna, study, storage, multi, names, max_tv, scale=None) -> OptunaResult:
    done = _complete(optuna, study)
    if not done:
        return OptunaResult(study.study_name, storage, 0, (), (), {}, -1)
    first = min(done, key=lambda t: t.number)
    pool = [t for t in (study.best_trials if multi else done) if _feasible(t, max_tv)]
    if not pool:  # nothing feasible yet: the best of all, flagged in the result
        pool = study.best_trials if multi else done
    best = min(pool, key=lambda t: (t.values[0], t.number))
    return OptunaResult(study_name=study.study_name, storage=storage, n_trials=len(done),
                        start=tuple(first.values), best=tuple(best.values),
                        best_params=_to_gains({k: best.params[k] for k in names}, scale),
                        best_number=best.number, best_feasible=_feasible(best, max_tv),
                        start_tv=first.user_attrs.get("tv_mean", math.nan),
                        best_tv=best.user_attrs.get("tv_mean", math.nan))


def _write_optuna(optuna, study, result, out, case, controller, multi, settings) -> dict:
    files = {}
    done = _complete(optuna, study)
    front = {t.number for t in study.best_trials} if multi and done else set()
    rows = []
    for t in study.trials:
        row = {"number": t.number, "state": t.state.name,
               "J": t.values[0] if t.values else math.nan}
        if multi:
            row["tv_mean"] = t.values[1] if t.values else math.nan
            row["pareto"] = t.number in front
        row.update({f"param_{k}": val for k, val in t.params.items()})
        row.update({f"attr_{k}": val for k, val in t.user_attrs.items()})
        rows.append(row)
    if rows:
        files["trials.csv"] = _write_csv(out / "trials.csv", rows)
    if done:
        comment = [f"{controller} parameters tuned with Optuna on case {case} "
                   f"(study {result.study_name!r}, trial {result.best_number})",
                   f"robust objective J = mean + {settings['kappa']:g} std of "
                   f"{settings['objective']} over {settings['mc_runs']} Monte Carlo draws: "
                   f"{result.best[0]:.6g} ({start_label(case, controller)} "
                   f"{result.start[0]:.6g})"]
        if isinstance(case, str):  # a run file names the paper's cases only
            files["best.json"] = out / "best.json"
            _atomic.write_text(files["best.json"], json.dumps(
                {"case": case, "controller": controller, "params": result.best_params,
                 "comment": comment}, indent=2))
        else:
            files["optuna.toml"] = write_run_config(out / "optuna.toml", controller,
                                                    result.best_params, case=case,
                                                    comment=comment)
        label = start_label(case, controller)
        files["plot"] = (_plot_pareto(done, front, result, out / "pareto.png", label) if multi
                         else _plot_history(done, result, out / "history.png",
                                            settings["max_tv"], label))
    return files


def _plot_history(done, result, path: Path, max_tv=None, label="paper's parameters") -> Path:
    from .. import plotting

    fig = plotting.optuna_history_figure(
        [t.number for t in done], [t.values[0] for t in done], start=result.start[0],
        best=result.best[0], best_number=result.best_number, study_name=result.study_name,
        tv=[t.user_attrs.get("tv_mean", math.inf) for t in done], max_tv=max_tv,
        start_label=label)
    return plotting.save_figure(fig, path, formats=("png",))[0]


def _plot_pareto(done, front, result, path: Path, label="paper's parameters") -> Path:
    from .. import plotting

    fig = plotting.pareto_figure([t.values[0] for t in done], [t.values[1] for t in done],
                                 [t.number in front for t in done], start=result.start[:2],
                                 study_name=result.study_name, start_label=label)
    return plotting.save_figure(fig, path, formats=("png",))[0]


@contextlib.contextmanager
def quiet_optuna():
    """Optuna's own INFO lines (one per trial) would drown ours: warnings only while the
    command runs, then the previous level again."""
    try:
        import optuna
    except ImportError:
        yield
        return
    level = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        yield
    finally:
        optuna.logging.set_verbosity(level)
