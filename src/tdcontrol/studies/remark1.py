"""The paper's Remark 1 tuning procedure, automated (:func:`remark1`).

Its runs execute through the one runner of the project (:func:`tdcontrol.runner.run_chunk`), in
this process or on a Dask cluster; performance and chattering are measured as in
:mod:`~tdcontrol.studies._tuning_common` (:func:`objective_value`, :func:`chatter_value`).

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
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _validate as v
from ..cases import paper
from ..controllers import registry
from ..errors import ParameterError
from . import _tuning_common as common
from . import runner

__all__ = ["RULES", "DEGRADE", "CHATTER", "StepSweep", "Remark1Result", "scan_best",
           "scan_lowest", "scan_chatter", "default_grids", "remark1"]

RULES = ("best", "lowest", "chatter")
DEGRADE = 0.10
CHATTER = 2.0
_A_START = 1.01
#: The gains of the tuned ANTSM that :func:`remark1` reports, in this order.
_ANTSM_GAINS = (*registry.tunable_gains("antsm"), "L")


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
    t0 = time.perf_counter()
    own = "remark1"
    case = common._check_case(own, case)
    objective = v.check_choice(own, "objective", objective, common.OBJECTIVES)
    degrade = v.check_number(own, "degrade", degrade, lo=0.0)
    chatter = v.check_number(own, "chatter", chatter, lo=1.0, lo_open=True)
    a_start = v.check_number(own, "a_start", a_start, lo=1.0, hi=2.0, lo_open=True,
                             hi_open=True)
    grid = _check_grids(grids)
    if duration is not None:
        duration = v.check_number(own, "duration", duration, lo=0.0, lo_open=True)
    run_fixed = {} if duration is None else {"duration": duration}

    with common._target(scheduler, n_workers, client) as cl:
        proc = _Procedure(case=case, objective=objective, degrade=degrade, chatter=chatter,
                          run_fixed=run_fixed, client=cl, log=log or (lambda line: None),
                          progress=progress or (lambda phase, done, total, label: None),
                          runs_total=sum(len(values) for values in grid.values()) + 2)
        params = _six_steps(proc, grid, a_start)
        final_row, paper_row = _final_pair(proc, params)

    steps = tuple(proc.steps)
    result = Remark1Result(
        case=case, objective=objective, steps=steps, params=params,
        final_value=common.objective_value(final_row, objective),
        paper_value=common.objective_value(paper_row, objective), final_row=final_row,
        paper_row=paper_row, wall_time=time.perf_counter() - t0,
        n_runs=sum(len(s.values) for s in steps) + 2)
    proc.log(f"tuned: {objective} {result.final_value:.4g}; paper's parameters: "
             f"{result.paper_value:.4g}")
    if out is not None:
        files = _write_remark1(result, Path(out), degrade=degrade, chatter=chatter,
                               duration=duration)
        result = Remark1Result(**{**result.__dict__, "files": files})
    return result


@dataclass
class _Procedure:
    """One run of the procedure: its settings, where the runs execute, the sweeps done so far
    and the chattering reference (the torque TV of its first finished run, set in step 1).
    Every grid is scanned whole, plus the final pair (tuned, paper's): ``runs_total`` is
    known from the start."""

    case: int
    objective: str
    degrade: float
    chatter: float
    run_fixed: dict
    client: object
    log: Callable[[str], None]
    progress: Callable[[str, int, int, str], None]
    runs_total: int
    steps: list = field(default_factory=list)
    tv_ref: float | None = None

    def sweep(self, step: int, parameter: str, controller: str, held: Mapping, values,
              rule: str, make: Callable[[float], dict]) -> float:
        """Run one step's grid, choose by ``rule``, record the sweep; the chosen value."""
        rows, obj, tv = self._run_grid(controller, held, values, make)
        if self.tv_ref is None:
            self.tv_ref = _reference_tv(tv, step)
        chosen, scanned = self._choose(step, parameter, rule, obj, tv)
        result = StepSweep(step=step, parameter=parameter, controller=controller,
                           held=dict(held), values=tuple(values), rule=rule, rows=rows,
                           objective=obj, chatter=tv, scanned=scanned,
                           chosen_index=chosen, chosen=float(values[chosen]),
                           chatter_reference=self.tv_ref)
        self.steps.append(result)
        self.progress("tune", sum(len(st.values) for st in self.steps), self.runs_total,
                      f"step {step}: {parameter}")
        self.log(f"step {step}: {parameter} = {result.chosen:g} ({self.objective} "
                 f"{obj[chosen]:.4g}, torque TV {tv[chosen]:.4g} N m; scanned {scanned} of "
                 f"{len(values)} values, rule {rule})")
        return result.chosen

    def _run_grid(self, controller, held, values, make) -> tuple[tuple, tuple, tuple]:
        """The runner's rows of one grid, their objectives and torque TVs."""
        specs = [{"run": i, "case": self.case, "controller": controller, "seed": 0,
                  "overrides": {**self.run_fixed, **held, **make(x)}}
                 for i, x in enumerate(values)]
        rows = tuple(runner.run_specs(specs, client=self.client))
        obj = tuple(common.objective_value(r, self.objective) for r in rows)
        tv = tuple(common.chatter_value(r) for r in rows)
        return rows, obj, tv

    def _choose(self, step, parameter, rule, obj, tv) -> tuple[int, int]:
        """``(chosen, scanned)`` by the step's rule; no acceptable value is an error that
        says how to widen the search."""
        try:
            if rule == "chatter":
                return scan_chatter(tv, self.chatter, self.tv_ref)
            calm = [x <= self.chatter * self.tv_ref for x in tv]
            return _SCANS[rule](obj, self.degrade, calm)
        except ParameterError:
            raise ParameterError(
                f"remark1: step {step} ({parameter}): no value of the grid gave a finished "
                f"run whose torque total variation stays within {self.chatter:g} x "
                f"{self.tv_ref:.4g} N m (the first run of step 1); widen or move the grid, "
                "or raise chatter", owner="remark1", name="grids") from None


def _reference_tv(tv: Sequence[float], step: int) -> float:
    """The chattering reference: the first finite torque TV of the procedure's first sweep."""
    finite = [x for x in tv if math.isfinite(x)]
    if not finite:
        raise ParameterError(f"remark1: no run of step {step} finished; widen or "
                             "move the grid", owner="remark1", name="grids")
    return finite[0]


def _six_steps(proc: _Procedure, grid: Mapping, a_start: float) -> dict:
    """The paper's six steps in order, each holding what the earlier ones chose; the tuned
    ANTSM gains."""
    g = paper.PAPER_GAINS
    sweep = proc.sweep
    # Steps 1-3: K_hat = 0 identically, i.e. Controller 2 (CNTSM), see the docstring.
    held = {"k": 1.0, "a": a_start, "rho1": 1.0, "rho2": 1.0, "beta": g["beta"],
            "phi": g["phi"], "L": g["L"]}
    held["M_bar"] = sweep(1, "M_bar", "cntsm", held, grid["M_bar"], "best",
                          lambda x: {"M_bar": x})
    held["k"] = sweep(2, "k", "cntsm", held, grid["k"], "best", lambda x: {"k": x})
    held["a"] = sweep(2, "a", "cntsm", held, grid["a"], "best", lambda x: {"a": x})
    held["rho1"] = sweep(3, "rho1", "cntsm", held, grid["rho1"], "best",
                         lambda x: {"rho1": x})
    held["rho2"] = sweep(3, "rho2", "cntsm", held, grid["rho2"], "best",
                         lambda x: {"rho2": x})
    # Step 4: eta = 0 (adaptation off), K_hat = K_max throughout.
    frozen = {**held, "adaptive": False, "eta": g["eta"], "Delta": g["Delta"]}
    K_max = sweep(4, "K_max", "antsm", frozen, grid["K_max"], "chatter",
                  lambda x: {"K_max": x, "K_min": x, "K0": x})
    # Step 5: eta = 0, K_hat = K_min throughout, K_min lowered from K_max.
    frozen["K_max"] = K_max
    K_min = sweep(5, "K_min", "antsm", frozen, [K_max * f for f in grid["K_min"]],
                  "lowest", lambda x: {"K_min": x, "K0": x})
    # Step 6: adaptation on from K_hat(0) = K_min: eta, then Delta.
    adaptive = {**held, "K_min": K_min, "K_max": K_max, "Delta": g["Delta"]}
    adaptive["eta"] = sweep(6, "eta", "antsm", adaptive, grid["eta"], "best",
                            lambda x: {"eta": x})
    adaptive["Delta"] = sweep(6, "Delta", "antsm", adaptive, grid["Delta"], "best",
                              lambda x: {"Delta": x})
    return {name: float(adaptive[name]) for name in _ANTSM_GAINS}


def _final_pair(proc: _Procedure, params: Mapping) -> tuple[dict, dict]:
    """The runs of the tuned and of the paper's parameters on the nominal case."""
    g = paper.PAPER_GAINS
    final_specs = [
        {"run": 0, "case": proc.case, "controller": "antsm", "seed": 0,
         "overrides": {**proc.run_fixed, **params}},
        {"run": 1, "case": proc.case, "controller": "antsm", "seed": 0,
         "overrides": {**proc.run_fixed, **{k: g[k] for k in _ANTSM_GAINS}}},
    ]
    final_row, paper_row = runner.run_specs(final_specs, client=proc.client)
    proc.progress("tune", proc.runs_total, proc.runs_total, "tuned and paper's parameters")
    return final_row, paper_row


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
        files[f"{name}.csv"] = common._write_csv(out / f"{name}.csv", _step_rows(s))
        files[f"{name}.png"] = _plot_step(s, out / f"{name}.png", result.objective,
                                          degrade=degrade, chatter=chatter)
    summary = [{"step": s.step, "parameter": s.parameter, "controller": s.controller,
                "rule": s.rule, "chosen": s.chosen, "objective": s.objective[s.chosen_index],
                "chatter_tv": s.chatter[s.chosen_index], "scanned": s.scanned,
                "grid_size": len(s.values)} for s in result.steps]
    files["steps.csv"] = common._write_csv(out / "steps.csv", summary)
    comment = [
        f"ANTSM parameters tuned by the Remark 1 procedure on case {result.case}",
        f"objective {result.objective}: tuned {result.final_value:.6g}, paper's "
        f"parameters {result.paper_value:.6g}",
        f"rules: degrade {degrade:g}, chatter {chatter:g}"
        + (f", runs shortened to {duration:g} s" if duration is not None else ""),
    ]
    files["remark1.toml"] = common.write_run_config(out / "remark1.toml", "antsm",
                                                    result.params, case=result.case,
                                                    comment=comment)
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



# -- plots --------------------------------------------------------------------------------------
# Drawn by tdcontrol.plotting, imported only here so that tuning never imports matplotlib
# before it writes a figure.

def _plot_step(s: StepSweep, path: Path, objective: str, *, degrade, chatter) -> Path:
    from .. import plotting

    fig = plotting.tuning_step_figure(s, objective, degrade=degrade, chatter=chatter)
    return plotting.save_figure(fig, path, formats=("png",))[0]

