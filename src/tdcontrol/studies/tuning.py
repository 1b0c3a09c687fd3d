"""Tuning the controllers: the paper's Remark 1 procedure, automated, and Optuna studies.

Both run their simulations through the one runner of the project
(:func:`tdcontrol.runner.run_chunk`), in this process or on a Dask cluster.

**Performance** is a named objective of one run, merged over the joints by
:func:`tdcontrol.runner.combined_metric`. The default, ``"rmse"``, is the root mean square of the
tracking error over both joints and every sample, ``sqrt((RMSE_1^2 + RMSE_2^2) / 2)`` [rad]; any
name of :data:`OBJECTIVES` may replace it. A run that diverges has an infinite objective.
The **chattering** measure is the torque's total variation summed over the joints [N m]
(:func:`tdcontrol.metrics.torque_total_variation`): it grows with every switch of the torque.

Remark 1 (:func:`remark1`)
--------------------------

Six steps, in the paper's order, each a sweep of one parameter with the others held as the
step prescribes; the value a step chooses is held by all later steps.

1. ``k = a = rho1 = rho2 = 1``, ``eta = K_hat(0) = 0``: raise ``M_bar``.
2. Same, ``M_bar`` from step 1: lower ``k``; then raise ``a`` from 1 towards 2.
3. ``eta = K_hat(0) = 0``: raise ``rho1`` (``rho2 = 1``), then ``rho2``.
4. ``eta = 0``, ``K_hat(0) = K_max``: raise ``K_max`` until the torque chatters.
5. ``eta = 0``, ``K_hat(0) = K_min``: lower ``K_min`` from ``K_max``.
6. ``K_hat(0) = K_min``, adaptation on: raise ``eta``; then raise ``Delta``.

How the paper's settings are realised:

* ``eta = K_hat(0) = 0`` (steps 1-3): with ``K_hat`` identically zero the switching term
  ``M_bar K_hat sat(s/phi)`` of eq. (39) vanishes and the law *is* Controller 2, eq. (37),
  so these steps run :class:`~tdcontrol.CNTSM` (the :class:`~tdcontrol.ANTSM` class needs
  ``K_min > 0``).
* ``a = 1`` (steps 1 and 2): the law needs ``a`` in (1, 2), so ``a`` is held at ``a_start``
  (default 1.01), just above 1; step 2's sweep of ``a`` starts there.
* ``eta = 0`` with a fixed ``K_hat`` (steps 4 and 5): ANTSM with ``adaptive=False``, which
  freezes ``K_hat`` at ``K0`` (the adaptation rate is exactly 0). Step 4 sets
  ``K_min = K0 = K_max``; step 5 sets ``K0 = K_min`` and keeps step 4's ``K_max``.
* ``beta``, ``phi`` and ``L``, which Remark 1 does not tune, keep the paper's values; ``Delta``
  keeps the paper's 0.002 until step 6 tunes it.

Each sweep runs its whole grid (cheap, and the tables show what lies beyond the choice), then
a rule scans the values in the prescribed direction. Two thresholds, both arguments:

* the torque **chatters** when its total variation exceeds ``chatter`` (default 2) times the
  *reference*: the total variation of the procedure's first finished run (the first value of
  step 1's grid; by default the smallest ``M_bar``, the weakest feedback and a smooth
  torque), or when the run diverged;
* a value **degrades** the performance when its objective is more than ``degrade`` (default
  10 %) above the best so far, when the run diverged, or when its torque chatters.

The rules:

* ``best`` (steps 1, 2, 3, 6): from the first value that neither diverges nor chatters, stop at
  the first value that degrades; choose the best value scanned. ("Raise ``M_bar`` until the
  performance degrades"; the other steps' "check the performance" reads the same way. Without
  the chattering test the RMSE alone would drive every step to gains whose torque switches at
  the sample rate.)
* ``chatter`` (step 4): choose the largest ``K_max`` before the first value that chatters.
* ``lowest`` (step 5): lowering ``K_min`` is worth it as long as the performance does not
  degrade; choose the lowest ``K_min`` scanned before it degrades, so that the adaptive gain
  can fall as far as the tracking allows.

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
paper's parameters, so the improvement over the starting point is on record.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from ..cases import paper
from ..controllers import gains_for_dt, registry
from ..controllers.gains import PAPER_DT
from ..errors import MissingDependency, ParameterError, StorageError
from . import _optuna_storage as ostore
from . import distributed, runner, sweep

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
    "run_config",
    "write_run_config",
]

#: Objectives by name: a per-joint metric of :func:`tdcontrol.metrics.summary` merged over the
#: joints (:func:`tdcontrol.runner.combined_metric`).
OBJECTIVES = ("rmse", "rmse_after_1s", "max_abs_error", "iae", "ise", "itae")
RULES = ("best", "lowest", "chatter")
DEGRADE = 0.10
CHATTER = 2.0
_A_START = 1.01

#: Search ranges of :func:`optimize`: name -> (low, high, log scale). ``K_extra`` is
#: ``K_max - K_min``. Every range holds the paper's value.
SEARCH_SPACE = {
    "k": (0.01, 10.0, True),
    "a": (1.01, 1.99, False),
    "rho1": (0.1, 100.0, True),
    "rho2": (0.1, 100.0, True),
    "beta": (0.05, 0.95, False),
    "eta": (0.1, 1000.0, True),
    "Delta": (1e-5, 0.05, True),
    "K_min": (0.05, 50.0, True),
    "K_extra": (0.01, 200.0, True),
    "phi": (0.005, 0.5, True),
    "M_bar": (0.005, 1.0, True),
    "kp": (1.0, 2000.0, True),
    "kd": (0.1, 200.0, True),
}
#: The parameters :func:`optimize` tunes, per controller: the numeric gains of its law and
#: ``M_bar`` (:func:`tdcontrol.controllers.tunable_gains`), ``K_max`` searched as ``K_extra``.
TUNABLE = {name: tuple("K_extra" if g == "K_max" else g for g in registry.tunable_gains(name))
           for name in registry.NAMES if not registry.is_model_based(name)}
#: The gains of the tuned ANTSM that :func:`remark1` reports, in this order.
_ANTSM_GAINS = (*registry.tunable_gains("antsm"), "L")


# -- objectives ---------------------------------------------------------------------------------

def objective_value(row: Mapping, objective: str = "rmse") -> float:
    """The performance of one run (a row of the runner): the named metric merged over the
    joints, ``inf`` when the run did not finish (status other than ``"ok"``)."""
    objective = v.check_choice("objective_value", "objective", objective, OBJECTIVES)
    if row.get("status") != "ok":
        return math.inf
    value = runner.combined_metric(row, objective)
    return value if math.isfinite(value) else math.inf


def chatter_value(row: Mapping) -> float:
    """The chattering measure of one run: total variation of the torque summed over the
    joints [N m]; ``inf`` when the run did not finish."""
    if row.get("status") != "ok":
        return math.inf
    value = runner.combined_metric(row, "tau_total_variation")
    return value if math.isfinite(value) else math.inf


# -- the scan rules (pure functions of the measured values) ---------------------------------------

def _first(values: Sequence[float], ok: Sequence[bool], owner: str) -> int:
    for i, val in enumerate(values):
        if math.isfinite(val) and ok[i]:
            return i
    raise ParameterError(f"{owner}: no value of the sweep gave a finished run without "
                         "chattering; widen or move the grid", owner=owner, name="values")


def _acceptable(n: int, acceptable) -> list[bool]:
    return [True] * n if acceptable is None else [bool(x) for x in acceptable]


def scan_best(objective: Sequence[float], degrade: float = DEGRADE,
              acceptable: Sequence[bool] | None = None) -> tuple[int, int]:
    """Scan ``objective`` in order: from the first acceptable value on, stop at the first one
    that degrades (more than ``degrade`` above the best so far, not finite, or not
    acceptable) and choose the best value scanned.

    Args:
        objective: per value of the grid, in the order of the scan.
        degrade: relative rise that counts as degraded, >= 0.
        acceptable: per value, False where the torque chatters (default: all acceptable).

    Returns:
        ``(chosen, scanned)``: the index of the best value and how many values the scan
        looked at (the one that stopped it included).
    """
    degrade = v.check_number("scan_best", "degrade", degrade, lo=0.0)
    ok = _acceptable(len(objective), acceptable)
    start = _first(objective, ok, "scan_best")
    best = start
    for i in range(start + 1, len(objective)):
        f = objective[i]
        if not ok[i] or not math.isfinite(f) or f > (1.0 + degrade) * objective[best]:
            return best, i + 1
        if f < objective[best]:
            best = i
    return best, len(objective)


def scan_lowest(objective: Sequence[float], degrade: float = DEGRADE,
                acceptable: Sequence[bool] | None = None) -> tuple[int, int]:
    """Like :func:`scan_best`, but choose the last value scanned before the one that stops
    the scan (the grid runs from high to low: the lowest acceptable value).

    Returns:
        ``(chosen, scanned)``.
    """
    degrade = v.check_number("scan_lowest", "degrade", degrade, lo=0.0)
    ok = _acceptable(len(objective), acceptable)
    start = _first(objective, ok, "scan_lowest")
    best = objective[start]
    for i in range(start + 1, len(objective)):
        f = objective[i]
        if not ok[i] or not math.isfinite(f) or f > (1.0 + degrade) * best:
            return i - 1, i + 1
        best = min(best, f)
    return len(objective) - 1, len(objective)


def scan_chatter(chatter: Sequence[float], ratio: float = CHATTER,
                 reference: float | None = None) -> tuple[int, int]:
    """Scan the chattering measure in order; the torque chatters when the measure exceeds
    ``ratio * reference`` (default reference: the first finite value) or is not finite.
    Choose the last value before the first that chatters.

    Returns:
        ``(chosen, scanned)``; ``chosen`` is the first value when even that one chatters.
    """
    ratio = v.check_number("scan_chatter", "chatter", ratio, lo=1.0, lo_open=True)
    if reference is None:
        reference = chatter[_first(chatter, [True] * len(chatter), "scan_chatter")]
    reference = v.check_number("scan_chatter", "reference", reference, lo=0.0)
    for i, c in enumerate(chatter):
        if not math.isfinite(c) or c > ratio * reference:
            return max(i - 1, 0), i + 1
    return len(chatter) - 1, len(chatter)


_SCANS = {"best": scan_best, "lowest": scan_lowest, "chatter": scan_chatter}


# -- Remark 1 -----------------------------------------------------------------------------------

def default_grids() -> dict:
    """The values each Remark 1 sweep tries, in the order of the scan (a fresh dict).

    ``K_min`` holds fractions of the ``K_max`` chosen in step 4 (1 first: "from K_max").
    """
    return {
        "M_bar": [0.005, 0.01, 0.02, 0.03, 0.05, 0.07, 0.1, 0.12, 0.15, 0.2, 0.25, 0.3, 0.4,
                  0.5, 0.7, 1.0],
        "k": [10.0, 5.0, 3.0, 2.0, 1.5, 1.0, 0.7, 0.5, 0.3, 0.2, 0.1, 0.07, 0.05, 0.03, 0.02,
              0.01, 0.005, 0.003, 0.002, 0.0015, 0.001],
        "a": [_A_START, 1.05, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 1.95],
        "rho1": [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0,
                 1e4, 2e4, 5e4],
        "rho2": [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0],
        "K_max": [0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0, 70.0, 100.0,
                  150.0, 200.0, 300.0, 500.0],
        "K_min": [1.0, 0.7, 0.5, 0.3, 0.2, 0.1, 0.05, 0.02, 0.01],
        "eta": [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0],
        "Delta": [1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2],
    }


@dataclass(frozen=True)
class StepSweep:
    """One sweep of the Remark 1 procedure.

    Attributes:
        step: the paper's step number (1-6). parameter: the swept parameter.
        controller: ``"cntsm"`` (steps 1-3) or ``"antsm"``.
        held: the other parameters, as given to :func:`tdcontrol.paper.run`.
        values: the grid, in the order of the scan.
        rule: ``"best"``, ``"lowest"`` or ``"chatter"`` (module docstring).
        rows: the runner's row per value. objective, chatter: per value.
        scanned: values the rule looked at. chosen_index, chosen: the choice.
        chatter_reference: the torque total variation [N m] the chattering test compares
            with (that of the procedure's first finished run).
    """

    step: int
    parameter: str
    controller: str
    held: dict
    values: tuple
    rule: str
    rows: tuple
    objective: tuple
    chatter: tuple
    scanned: int
    chosen_index: int
    chosen: float
    chatter_reference: float = math.nan

    @property
    def label(self) -> str:
        return f"step{self.step}_{self.parameter}"


@dataclass(frozen=True)
class Remark1Result:
    """The outcome of :func:`remark1`.

    Attributes:
        case: the paper's case. objective: its name.
        steps: the sweeps, in order. params: the tuned ANTSM gains.
        final_value, paper_value: the objective of the tuned and of the paper's parameters
            on the nominal case (same duration as the sweeps).
        files: what was written (name -> path); empty without ``out``.
        wall_time: [s]. n_runs: simulations run.
    """

    case: int
    objective: str
    steps: tuple
    params: dict
    final_value: float
    paper_value: float
    final_row: dict
    paper_row: dict
    files: dict = field(default_factory=dict)
    wall_time: float = 0.0
    n_runs: int = 0


def _check_grids(grids) -> dict:
    out = default_grids()
    if grids is None:
        return out
    if not isinstance(grids, Mapping):
        raise ParameterError(f"remark1.grids must be a mapping parameter -> list of values, "
                             f"got {v.fmt(grids)}", owner="remark1", name="grids")
    v.check_no_unknown("remark1.grids", grids, out, what="parameter")
    for key, values in grids.items():
        arr = v.check_array("remark1", f"grids[{key!r}]", values, (None,))
        if arr.size == 0:
            raise ParameterError(f"remark1.grids[{key!r}] must hold at least one value",
                                 owner="remark1", name="grids", value=values)
        out[key] = [float(x) for x in arr]
    return out


def remark1(case: int = 1, *, objective: str = "rmse", degrade: float = DEGRADE,
            chatter: float = CHATTER, a_start: float = _A_START, grids: Mapping | None = None,
            duration: float | None = None, out=None, scheduler: str | None = None,
            n_workers: int | None = None, client=None,
            log: Callable[[str], None] | None = None,
            progress: Callable[[str, int, int, str], None] | None = None) -> Remark1Result:
    """Tune the proposed controller (ANTSM) by the six steps of the paper's Remark 1.

    Args:
        case: the paper's case (1, 2 or 3).
        objective: performance measure, one of :data:`OBJECTIVES` (default ``"rmse"``).
        degrade: relative rise of the objective above the best so far that counts as degraded
            (default 0.10).
        chatter: factor on the torque's total variation, relative to that of the first
            finished run of step 1, beyond which the torque counts as chattering (default 2).
        a_start: the ``a`` of steps 1 and 2 (the paper's ``a = 1``; ``a`` must be in (1, 2)).
        grids: replacements for some of :func:`default_grids` (parameter -> values in the
            order of the scan).
        duration: shorten every run to this many seconds (default: the case's duration).
        out: directory for the tables (CSV), plots (PNG) and the tuned parameters (TOML);
            nothing is written when None.
        scheduler, n_workers, client: run each sweep on Dask (see
            :func:`tdcontrol.studies.distributed.map_chunks`); default in-process.
        log: called with one line of text per step (e.g. ``print``).
        progress: called as ``progress("tune", runs_done, runs_total, label)`` after each
            step's sweep and after the final pair of runs (a progress display).

    Returns:
        A :class:`Remark1Result`.

    Raises:
        ParameterError: a bad argument, or a sweep in which no run finished.
    """
    t0 = time.perf_counter()
    own = "remark1"
    case = _check_case(own, case)
    objective = v.check_choice(own, "objective", objective, OBJECTIVES)
    degrade = v.check_number(own, "degrade", degrade, lo=0.0)
    chatter = v.check_number(own, "chatter", chatter, lo=1.0, lo_open=True)
    a_start = v.check_number(own, "a_start", a_start, lo=1.0, hi=2.0, lo_open=True,
                             hi_open=True)
    grid = _check_grids(grids)
    if duration is not None:
        duration = v.check_number(own, "duration", duration, lo=0.0, lo_open=True)
    run_fixed = {} if duration is None else {"duration": duration}
    log = log or (lambda line: None)
    progress = progress or (lambda phase, done, total, label: None)
    # Every grid is scanned whole, plus the final pair (tuned, paper's): the runs are known.
    runs_total = sum(len(values) for values in grid.values()) + 2
    g = paper.PAPER_GAINS
    steps: list[StepSweep] = []

    with _target(scheduler, n_workers, client) as cl:
        tv_ref = [None]  # torque TV of the procedure's first finished run (set in step 1)

        def sweep_step(step, parameter, controller, held, values, rule, make):
            specs = [{"run": i, "case": case, "controller": controller, "seed": 0,
                      "overrides": {**run_fixed, **held, **make(x)}}
                     for i, x in enumerate(values)]
            rows = tuple(runner.run_specs(specs, client=cl))
            obj = tuple(objective_value(r, objective) for r in rows)
            tv = tuple(chatter_value(r) for r in rows)
            if tv_ref[0] is None:
                finite = [x for x in tv if math.isfinite(x)]
                if not finite:
                    raise ParameterError(f"{own}: no run of step {step} finished; widen or "
                                         "move the grid", owner=own, name="grids")
                tv_ref[0] = finite[0]
            try:
                if rule == "chatter":
                    chosen, scanned = scan_chatter(tv, chatter, tv_ref[0])
                else:
                    calm = [x <= chatter * tv_ref[0] for x in tv]
                    chosen, scanned = _SCANS[rule](obj, degrade, calm)
            except ParameterError:
                raise ParameterError(
                    f"{own}: step {step} ({parameter}): no value of the grid gave a finished "
                    f"run whose torque total variation stays within {chatter:g} x "
                    f"{tv_ref[0]:.4g} N m (the first run of step 1); widen or move the grid, "
                    "or raise chatter", owner=own, name="grids") from None
            result = StepSweep(step=step, parameter=parameter, controller=controller,
                               held=dict(held), values=tuple(values), rule=rule, rows=rows,
                               objective=obj, chatter=tv, scanned=scanned,
                               chosen_index=chosen, chosen=float(values[chosen]),
                               chatter_reference=tv_ref[0])
            steps.append(result)
            progress("tune", sum(len(st.values) for st in steps), runs_total,
                     f"step {step}: {parameter}")
            log(f"step {step}: {parameter} = {result.chosen:g} ({objective} "
                f"{obj[chosen]:.4g}, torque TV {tv[chosen]:.4g} N m; scanned {scanned} of "
                f"{len(values)} values, rule {rule})")
            return result.chosen

        # Steps 1-3: K_hat = 0 identically, i.e. Controller 2 (CNTSM), see the docstring.
        held = {"k": 1.0, "a": a_start, "rho1": 1.0, "rho2": 1.0, "beta": g["beta"],
                "phi": g["phi"], "L": g["L"]}
        held["M_bar"] = sweep_step(1, "M_bar", "cntsm", held, grid["M_bar"], "best",
                                   lambda x: {"M_bar": x})
        held["k"] = sweep_step(2, "k", "cntsm", held, grid["k"], "best", lambda x: {"k": x})
        held["a"] = sweep_step(2, "a", "cntsm", held, grid["a"], "best", lambda x: {"a": x})
        held["rho1"] = sweep_step(3, "rho1", "cntsm", held, grid["rho1"], "best",
                                  lambda x: {"rho1": x})
        held["rho2"] = sweep_step(3, "rho2", "cntsm", held, grid["rho2"], "best",
                                  lambda x: {"rho2": x})
        # Step 4: eta = 0 (adaptation off), K_hat = K_max throughout.
        frozen = {**held, "adaptive": False, "eta": g["eta"], "Delta": g["Delta"]}
        K_max = sweep_step(4, "K_max", "antsm", frozen, grid["K_max"], "chatter",
                           lambda x: {"K_max": x, "K_min": x, "K0": x})
        # Step 5: eta = 0, K_hat = K_min throughout, K_min lowered from K_max.
        frozen["K_max"] = K_max
        K_min = sweep_step(5, "K_min", "antsm", frozen, [K_max * f for f in grid["K_min"]],
                           "lowest", lambda x: {"K_min": x, "K0": x})
        # Step 6: adaptation on from K_hat(0) = K_min: eta, then Delta.
        adaptive = {**held, "K_min": K_min, "K_max": K_max, "Delta": g["Delta"]}
        adaptive["eta"] = sweep_step(6, "eta", "antsm", adaptive, grid["eta"], "best",
                                     lambda x: {"eta": x})
        adaptive["Delta"] = sweep_step(6, "Delta", "antsm", adaptive, grid["Delta"], "best",
                                       lambda x: {"Delta": x})

        params = {name: float(adaptive[name]) for name in _ANTSM_GAINS}
        final_specs = [
            {"run": 0, "case": case, "controller": "antsm", "seed": 0,
             "overrides": {**run_fixed, **params}},
            {"run": 1, "case": case, "controller": "antsm", "seed": 0,
             "overrides": {**run_fixed, **{k: g[k] for k in _ANTSM_GAINS}}},
        ]
        final_row, paper_row = runner.run_specs(final_specs, client=cl)
        progress("tune", runs_total, runs_total, "tuned and paper's parameters")

    result = Remark1Result(
        case=case, objective=objective, steps=tuple(steps), params=params,
        final_value=objective_value(final_row, objective),
        paper_value=objective_value(paper_row, objective), final_row=final_row,
        paper_row=paper_row, wall_time=time.perf_counter() - t0,
        n_runs=sum(len(s.values) for s in steps) + 2)
    log(f"tuned: {objective} {result.final_value:.4g}; paper's parameters: "
        f"{result.paper_value:.4g}")
    if out is not None:
        files = _write_remark1(result, Path(out), degrade=degrade, chatter=chatter,
                               duration=duration)
        result = Remark1Result(**{**result.__dict__, "files": files})
    return result


def _target(scheduler, n_workers, client):
    """The execution context: a client we hold for the whole procedure, or None (in-process)."""
    if client is None:
        return distributed.connect(scheduler=scheduler, n_workers=n_workers)
    if scheduler is not None or n_workers is not None:
        raise ParameterError("give at most one of scheduler, n_workers and client",
                             owner="tuning", name="client")
    return contextlib.nullcontext(client)


def _check_case(owner: str, case) -> int:
    return v.check_int(owner, "case", case, lo=min(paper.CASES), hi=max(paper.CASES))


def _write_csv(path: Path, rows: list[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k, "")) for k in keys})
    return path


def _csv_value(x):
    if isinstance(x, float):
        return repr(x)
    if isinstance(x, list):
        return json.dumps(x)
    return x


def _step_rows(s: StepSweep) -> list[dict]:
    out = []
    for i, (x, row) in enumerate(zip(s.values, s.rows, strict=True)):
        out.append({"step": s.step, "parameter": s.parameter, "value": x,
                    "objective": s.objective[i], "chatter_tv": s.chatter[i],
                    "scanned": i < s.scanned, "chosen": i == s.chosen_index,
                    "rule": s.rule, "controller": s.controller,
                    **{k: val for k, val in row.items()
                       if k not in ("run", "point", "mc", "case", "controller")}})
    return out


def _write_remark1(result: Remark1Result, out: Path, *, degrade, chatter, duration) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    for i, s in enumerate(result.steps, start=1):
        name = f"{i:02d}_{s.label}"
        files[f"{name}.csv"] = _write_csv(out / f"{name}.csv", _step_rows(s))
        files[f"{name}.png"] = _plot_step(s, out / f"{name}.png", result.objective,
                                          degrade=degrade, chatter=chatter)
    summary = [{"step": s.step, "parameter": s.parameter, "controller": s.controller,
                "rule": s.rule, "chosen": s.chosen, "objective": s.objective[s.chosen_index],
                "chatter_tv": s.chatter[s.chosen_index], "scanned": s.scanned,
                "grid_size": len(s.values)} for s in result.steps]
    files["steps.csv"] = _write_csv(out / "steps.csv", summary)
    comment = [
        f"ANTSM parameters tuned by the Remark 1 procedure on case {result.case}",
        f"objective {result.objective}: tuned {result.final_value:.6g}, paper's "
        f"parameters {result.paper_value:.6g}",
        f"rules: degrade {degrade:g}, chatter {chatter:g}"
        + (f", runs shortened to {duration:g} s" if duration is not None else ""),
    ]
    files["remark1.toml"] = write_run_config(out / "remark1.toml", "antsm", result.params,
                                             case=result.case, comment=comment)
    with open(out / "remark1.json", "w") as fh:
        json.dump({"case": result.case, "objective": result.objective,
                   "final_value": result.final_value, "paper_value": result.paper_value,
                   "params": result.params, "paper_params": {k: paper.PAPER_GAINS[k]
                                                            for k in _ANTSM_GAINS},
                   "steps": summary, "degrade": degrade, "chatter": chatter,
                   "duration": duration, "n_runs": result.n_runs,
                   "wall_time": result.wall_time}, fh, indent=2, default=_json_default)
    files["remark1.json"] = out / "remark1.json"
    return files


def _json_default(x):
    if isinstance(x, float | np.floating):
        return None if not math.isfinite(x) else float(x)
    return str(x)


# -- run-config output --------------------------------------------------------------------------

def run_config(controller: str, params: Mapping, *, case: int = 1) -> dict:
    """The run-file document (:mod:`tdcontrol.cases.run_files`) that runs ``controller`` with
    ``params`` on ``case``: ``{"case": 1, "controller": {"name": ..., <params>}}``."""
    name = v.check_choice("run_config", "controller", controller, paper.CONTROLLERS)
    doc = {"case": _check_case("run_config", case), "controller": {"name": name}}
    for key, val in params.items():
        doc["controller"][key] = val.tolist() if isinstance(val, np.ndarray) else val
    return doc


def write_run_config(path, controller: str, params: Mapping, *, case: int = 1,
                     comment: Sequence[str] = ()) -> Path:
    """Write :func:`run_config` as TOML that ``tdcontrol run --config`` reads; ``comment``
    lines head the file. The document is checked by building it before it is written."""
    from ..cases import run_files as config

    doc = run_config(controller, params, case=case)
    config.from_document(doc)
    text = "".join(f"# {line}\n" for line in comment) + config.dumps(doc)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic.write_text(path, text)
    return path


# -- plots --------------------------------------------------------------------------------------
# Drawn by tdcontrol.plotting, imported only here so that tuning never imports matplotlib
# before it writes a figure.

def _plot_step(s: StepSweep, path: Path, objective: str, *, degrade, chatter) -> Path:
    from .. import plotting

    fig = plotting.tuning_step_figure(s, objective, degrade=degrade, chatter=chatter)
    return plotting.save_figure(fig, path, formats=("png",))[0]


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


def _start_point(controller: str) -> dict:
    """The paper's parameters in the coordinates of the search (``K_extra``)."""
    if controller == "tdc":
        # TDC's defaults at the paper's 1 ms (its constructor's gains follow dt).
        base = {**gains_for_dt("tdc", PAPER_DT), "M_bar": paper.PAPER_GAINS["M_bar"]}
    else:
        base = dict(paper.PAPER_GAINS)
        base["K_extra"] = base["K_max"] - base["K_min"]
    return {name: float(base[name]) for name in TUNABLE[controller]}


def _to_gains(point: Mapping) -> dict:
    """Controller gains from a point of the search: ``K_max = K_min + K_extra``."""
    gains = {}
    for key, val in point.items():
        if key == "K_extra":
            gains["K_max"] = point["K_min"] + val
        else:
            gains[key] = val
    return gains


@dataclass(frozen=True)
class OptunaResult:
    """The outcome of :func:`optimize`.

    Attributes:
        study_name, storage: where the study lives. n_trials: its completed trials.
        start: the robust objective(s) of the first trial (the paper's parameters).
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
        case: the paper's case. controller: ``"antsm"``, ``"cntsm"``, ``"ntsm"`` or ``"tdc"``.
        trials: trials to run now (a rerun adds to the study).
        mc_runs: Monte Carlo draws per trial (one batch of runs). mc_seed: their base seed,
            the same for every trial.
        kappa: weight of the standard deviation in ``J`` (>= 0).
        objective: per-run performance, one of :data:`OBJECTIVES`.
        multi_objective: add the mean torque total variation as a second objective.
        storage: an Optuna storage URL (``sqlite:///file.db``, ``postgresql://...``); default
            a SQLite file ``optuna.db`` in ``out``.
        study_name: default ``"case<case>-<controller>"`` (plus ``"-mo"`` when
            multi-objective). A study records its settings; continuing it with other
            settings raises.
        out: directory for the default storage, ``trials.csv``, the plot and the best
            parameters as a run file (``optuna.toml``); default ``tune-optuna-case<case>``.
        duration: shorten every run [s]. seed: seed of the sampler (TPE).
        space: replacements for ranges of :data:`SEARCH_SPACE` (name -> (low, high, log)).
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
    case = _check_case(own, case)
    controller = v.check_choice(own, "controller", controller, tuple(TUNABLE))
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
    rng_space = dict(SEARCH_SPACE)
    if space is not None:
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
    names = TUNABLE[controller]
    start = _start_point(controller)
    for name in names:
        lo, hi, _ = rng_space[name]
        if not lo <= start[name] <= hi:
            raise ParameterError(f"{own}.space[{name!r}] must contain the paper's value "
                                 f"{start[name]:g} (the first trial), got [{lo:g}, {hi:g}]",
                                 owner=own, name="space")
    out = Path(out) if out is not None else Path(f"tune-optuna-case{case}")
    out.mkdir(parents=True, exist_ok=True)
    if storage is None:
        storage = f"sqlite:///{(out / 'optuna.db').resolve()}"
    elif not isinstance(storage, str) or "://" not in storage:
        raise ParameterError(f"{own}.storage must be a database URL such as "
                             f"'sqlite:///optuna.db', got {v.fmt(storage)}", owner=own,
                             name="storage", value=storage)
    study_name = study_name or f"case{case}-{controller}" + ("-mo" if multi else "")
    settings = _study_settings(case, controller, mc_runs, mc_seed, kappa, objective, multi,
                               duration, rng_space, max_tv)
    log = log or (lambda line: None)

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
    recorded = study.user_attrs.get("tdcontrol")
    if recorded is None:
        ostore.retry(optuna, "record the study's settings", lambda: study.set_user_attr(
            "tdcontrol", json.loads(json.dumps(settings))), storage)
    elif recorded != json.loads(json.dumps(settings)):
        diff = sorted(k for k in settings if recorded.get(k) != json.loads(
            json.dumps(settings))[k])
        raise ParameterError(
            f"{own}: study {study_name!r} in {ostore.redact(storage)} was made with other "
            "settings "
            f"({', '.join(f'{k}: {recorded.get(k)!r}' for k in diff)}); use another study "
            "name to start a new study", owner=own, name="study_name", value=study_name)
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
    scenarios = sweep.draw_scenarios(mc_runs, mc_seed)
    fixed = {} if duration is None else {"duration": duration}

    def specs_for(trial) -> list[dict]:
        point = {}
        for name in names:
            lo, hi, log_scale = rng_space[name]
            point[name] = trial.suggest_float(name, lo, hi, log=log_scale)
        gains = _to_gains(point)
        out_specs = []
        for i, draw in enumerate(scenarios):
            draw = dict(draw)
            s = draw.pop("seed")
            out_specs.append({"run": i, "mc": i, "case": case, "controller": controller,
                              "seed": s, "overrides": {**fixed, **gains, **draw}})
        return out_specs

    def ask_into(batch):
        # One attempt of ostore.retry, so signals wait until the new trial is in the batch
        # (which the finally below fails if it is not told). The storage tags it with its
        # owner as it creates it (a later run fails it if this process dies before telling it).
        batch.append(study.ask())

    def record(trial, r):
        for attr in ("mean", "std", "tv_mean", "n_failed"):
            trial.set_user_attr(attr, r[attr])
        if max_tv is not None and hasattr(trial, "set_constraint"):
            trial.set_constraint("torque_tv", _tv_violation(r["tv_mean"], max_tv))

    def fail(trial):
        """Mark a trial not told FAIL, without masking the exception on its way out (a trial
        that an interrupted tell did finish raises UpdateFinishedTrialError here)."""
        try:
            ostore.retry(optuna, f"mark trial {trial.number} failed", lambda: study.tell(
                trial, state=optuna.trial.TrialState.FAIL), storage)
        except Exception:  # noqa: BLE001 - the outer exception is the one to report
            pass

    with _target(scheduler, n_workers, client) as cl, _outputs_on_failure(
            lambda: _write_optuna(optuna, study, _optuna_result(
                optuna, study, storage, multi, names, max_tv), out, case, controller, multi,
                settings)):
        parallel = 1 if cl is None else max(1, sum(cl.nthreads().values()))
        remaining = trials
        while remaining > 0:
            batch = []
            told = set()
            try:
                for _ in range(min(parallel, remaining)):
                    ostore.retry(optuna, "ask for a trial", lambda b=batch: ask_into(b), storage)
                tasks = []
                for trial in batch:
                    # Every storage write goes through ostore.retry: it waits out locks and
                    # holds interrupts until the write is whole (suggesting writes the value).
                    specs = ostore.retry(optuna, f"sample trial {trial.number}",
                                         lambda t=trial: specs_for(t), storage)
                    tasks.append((f"tdcontrol-trial-{trial.number}-"
                                  f"{runner._digest(specs)[:12]}", specs, trial))
                if cl is None:
                    results = {key: runner.run_chunk(specs) for key, specs, _ in tasks}
                else:
                    results = dict(distributed.map_chunks(
                        runner.run_chunk, [(k, s) for k, s, _ in tasks], client=cl))
                for key, _, trial in tasks:
                    r = robust_objective(results[key], kappa, objective)
                    ostore.retry(optuna, f"record trial {trial.number}",
                                 lambda t=trial, res=r: record(t, res), storage)
                    values = [r["J"], r["tv_mean"]] if multi else r["J"]
                    ostore.retry(optuna, f"tell trial {trial.number}",
                                 lambda t=trial, val=values: study.tell(t, val), storage)
                    told.add(trial.number)
                    log(f"trial {trial.number}: J = {r['J']:.5g} (mean {r['mean']:.5g}, std "
                        f"{r['std']:.3g}, torque TV {r['tv_mean']:.4g}, failed "
                        f"{r['n_failed']}/{mc_runs})")
                    if progress is not None:
                        progress("tune", trials - remaining + len(told), trials,
                                 f"trial {trial.number}")
            finally:
                for trial in batch:
                    if trial.number not in told:
                        fail(trial)
            remaining -= len(batch)

    result = _optuna_result(optuna, study, storage, multi, names, max_tv)
    files = _write_optuna(optuna, study, result, out, case, controller, multi, settings)
    return OptunaResult(**{**result.__dict__, "files": files,
                           "wall_time": time.perf_counter() - t0})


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


def _optuna_result(optuna, study, storage, multi, names, max_tv) -> OptunaResult:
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
                        best_params=_to_gains({k: best.params[k] for k in names}),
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
                   f"{result.best[0]:.6g} (paper's parameters {result.start[0]:.6g})"]
        files["optuna.toml"] = write_run_config(out / "optuna.toml", controller,
                                                result.best_params, case=case, comment=comment)
        files["plot"] = (_plot_pareto(done, front, result, out / "pareto.png") if multi
                         else _plot_history(done, result, out / "history.png",
                                            settings["max_tv"]))
    return files


def _plot_history(done, result, path: Path, max_tv=None) -> Path:
    from .. import plotting

    fig = plotting.optuna_history_figure(
        [t.number for t in done], [t.values[0] for t in done], start=result.start[0],
        best=result.best[0], best_number=result.best_number, study_name=result.study_name,
        tv=[t.user_attrs.get("tv_mean", math.inf) for t in done], max_tv=max_tv)
    return plotting.save_figure(fig, path, formats=("png",))[0]


def _plot_pareto(done, front, result, path: Path) -> Path:
    from .. import plotting

    fig = plotting.pareto_figure([t.values[0] for t in done], [t.values[1] for t in done],
                                 [t.number in front for t in done], start=result.start[:2],
                                 study_name=result.study_name)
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
