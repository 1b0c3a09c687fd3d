"""The runner: every study of tdcontrol executes its runs through :func:`run_chunk`.

A *run spec* is a mapping ``{"case", "controller", "overrides", "seed"}`` (plus the optional
indices ``run``, ``point``, ``mc``, and ``effects``: the arguments of
:class:`tdcontrol.PlantEffects` as a table, its row's columns ``effects.<name>``): the
arguments of :func:`tdcontrol.paper.run`, or, with ``case`` a name of the case catalogue
(:func:`tdcontrol.cases.available`: ``"case2-noiseB"``, ``"panda-payload"``...), those of
:func:`tdcontrol.cases.load`. A chunk of specs runs here or, as one task, on a Dask worker
(:mod:`tdcontrol.studies.distributed`); the runs of the paper's arm that share their structure
run as one batch (:func:`tdcontrol.simulate_batch`), and each row equals, bit for bit, the
metrics of ``paper.run(...).metrics()``; the runs of the other cases (the robot scenarios, the
Cartesian case) run one by one, each row the metrics of ``cases.load(...).run().metrics()``.

>>> from tdcontrol.studies import run_chunk
>>> (row,) = run_chunk([{"case": 1, "controller": "antsm", "seed": 0,
...                      "overrides": {"duration": 0.1}}])
>>> row["status"], sorted(row)[:3]
('ok', ['K_hat_max_j1', 'K_hat_max_j2', 'K_hat_mean_j1'])
>>> (row,) = run_chunk([{"case": "case2-noiseB", "controller": "tdc", "seed": 1,
...                      "overrides": {"duration": 0.1}}])    # a catalogue name
>>> row["case"], row["status"]
('case2-noiseB', 'ok')

A row's metric columns are ``<metric>_j<joint>`` for every metric of the table
:data:`tdcontrol.metrics.METRICS`; :func:`combined_metric` merges a metric's joints by the
table's rule.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .. import _validate as v
from .. import metrics as _metrics
from ..cases import catalogue, paper
from ..cases.settings import PaperSettings
from ..errors import ParameterError, ParameterTypeError, ShapeError, SimulationDiverged
from ..simulation import VELOCITY_SOURCES
from ..simulation.effects import PlantEffects, effects_kernel, flat_effects

__all__ = ["run_chunk", "run_specs", "metric_columns", "combined_metric", "COMBINED_METRICS"]



def _summary_keys() -> tuple[str, ...]:
    """The per-joint metrics of a row: the keys of the metric table, in its order."""
    return tuple(_metrics.METRICS)


def _n_joints() -> int:
    return paper.arm().n


def metric_columns(n: int | None = None) -> tuple[str, ...]:
    """The metric columns of a row: ``<metric>_j<joint>`` for every per-joint metric of
    :func:`tdcontrol.metrics.summary` and joints 1..n (default: the paper's arm, n = 2)."""
    n = _n_joints() if n is None else v.check_int("metric_columns", "n", n, lo=1)
    return tuple(f"{key}_j{j}" for key in _summary_keys() for j in range(1, n + 1))


#: Metrics that :func:`combined_metric` accepts by their summary name.
COMBINED_METRICS = tuple(_metrics.METRICS)


def combined_metric(columns: Mapping, metric: str) -> np.ndarray | float:
    """One value per run from the per-joint columns of ``metric``, merged by the rule of the
    metric table (:func:`tdcontrol.metrics.combine_joints`), or the column itself when
    ``metric`` names one.

    Args:
        columns: a row (``{"rmse_j1": 0.01, ...}``) or a table as a mapping column -> array.
        metric: a name of :data:`COMBINED_METRICS` or a column name such as ``"rmse_j1"``.

    Returns:
        A float for a row, an array of shape (runs,) for a table. NaN where a joint is NaN.
    """
    if isinstance(metric, str) and metric in columns:
        return _as_float(columns[metric])
    if metric not in COMBINED_METRICS:
        raise ParameterError(
            f"combined_metric.metric must be one of {', '.join(COMBINED_METRICS)} or a metric "
            f"column such as 'rmse_j1', got {v.fmt(metric)}",
            owner="combined_metric", name="metric", value=metric)
    cols = [c for c in columns if c.startswith(metric + "_j") and c[len(metric) + 2:].isdigit()]
    if not cols:
        raise ParameterError(
            f"combined_metric.columns must hold the columns {metric}_j1, {metric}_j2, ..., "
            f"got {', '.join(map(str, columns))}", owner="combined_metric", name="columns")
    stack = np.stack([_as_float(columns[c]) for c in sorted(cols)])
    out = _metrics.combine_joints(metric, stack)
    return float(out) if out.ndim == 0 else out


def _as_float(x):
    arr = np.asarray(x, dtype=float)
    return float(arr) if arr.ndim == 0 else arr


def _case_label(case) -> int | str:
    """A spec's case as its row holds it: the paper's number, or the catalogue name."""
    return case if isinstance(case, str) else int(case)


def _row_head(spec: Mapping) -> dict:
    return {"run": int(spec.get("run", 0)), "point": int(spec.get("point", 0)),
            "mc": int(spec.get("mc", 0)), "case": _case_label(spec["case"]),
            "controller": str(spec["controller"]), **dict(spec["overrides"]),
            **{f"effects.{k}": x for k, x in flat_effects(spec.get("effects") or {}).items()},
            "seed": int(spec["seed"])}


def _joints(case) -> int:
    """The joints of a spec's case (of its metric columns): the catalogue's count for a known
    name, else the paper's arm."""
    if isinstance(case, str) and case in catalogue.available():
        return catalogue.joints(case)
    return _n_joints()


@dataclass(frozen=True, eq=False)
class _Single:
    """One run of a catalogue case that does not batch (a robot scenario, the Cartesian
    case): the loaded case, simulated by its own run."""

    case: catalogue.Case
    seed: int
    effects: PlantEffects | None = None

    def simulate(self) -> tuple[str, str, dict]:
        try:
            result = self.case.run(**({} if self.effects is None else {"effects": self.effects}))
        except SimulationDiverged as exc:  # a run with throw=True; the cases do not ask
            result = exc.result
        n = self.case.joints
        if result is None or result.status != "ok":
            message = "" if result is None else result.message
            return ("diverged", message, dict.fromkeys(metric_columns(n), math.nan))
        summary = result.metrics()
        flat = {f"{key}_j{j + 1}": (math.nan if summary[key] is None or summary[key][j] is None
                                    else float(summary[key][j]))
                for key in _summary_keys() for j in range(result.n)}
        return "ok", "", flat


@dataclass(frozen=True, eq=False)
class _Job:
    """One run, built as :func:`tdcontrol.paper.run` builds it; ``key`` is what the runs of
    one batch must share."""

    key: tuple
    plant: object
    controller: object
    disturbance: object
    noise: object
    seed: int
    settings: PaperSettings
    trajectory: object
    delays: dict
    effects: PlantEffects | None = None


def _spec_effects(spec: Mapping, n: int) -> PlantEffects | None:
    """The spec's plant effects (``spec["effects"]``), checked for ``n`` joints, or None."""
    table = spec.get("effects")
    if not table:
        return None
    effects = PlantEffects(**table)
    effects_kernel("effects", effects, n)
    return effects


def _build(spec: Mapping) -> _Job | _Single:
    """The run :func:`tdcontrol.paper.run` would simulate for ``spec``
    (:func:`tdcontrol.paper.build_run`, the same settings and checks), or for a catalogue name
    the run of :func:`tdcontrol.cases.load` (a paper case's as the paper's, batched); raises the
    same kinds of errors."""
    number, overrides = spec["case"], dict(spec["overrides"])
    if isinstance(number, str):
        loaded = catalogue.load(number, spec["controller"], **overrides, seed=int(spec["seed"]))
        if loaded.paper_case is None:
            return _Single(case=loaded, seed=int(spec["seed"]),
                           effects=_spec_effects(spec, loaded.joints))
        number, overrides = loaded.paper_case, dict(loaded.overrides)
        overrides.pop("seed")
    case = paper.build_run(number, spec["controller"], **overrides, seed=int(spec["seed"]))
    s, ctrl = case.settings, case.controller
    v.check_choice("paper.run", "velocity", s.velocity, VELOCITY_SOURCES)
    noise_key = None if case.noise is None else (float(s.noise_sigma), case.noise.variant)
    effects = _spec_effects(spec, case.plant.n)
    key = (case.case, case.controller_name, float(s.duration), float(s.dt),
           int(s.substeps), s.velocity, noise_key, type(ctrl).__name__,
           ctrl.icfg.tobytes(), ctrl.state.shape, tuple(sorted(case.delays.items())),
           None if effects is None else _digest(effects.to_dict()))
    return _Job(key=key, plant=case.plant, controller=ctrl, disturbance=case.disturbance,
                noise=case.noise, seed=s.seed, settings=s, trajectory=case.trajectory,
                delays=case.delays, effects=effects)


def _batch_threads() -> int | None:
    """Numba threads for a batch: inside a Dask worker, the worker's own thread count (its
    processes already share the machine's cores); elsewhere numba's setting."""
    dist = sys.modules.get("distributed")
    if dist is None:
        return None
    try:
        worker = dist.get_worker()
    except ValueError:  # not inside a worker
        return None
    return max(1, int(getattr(worker.state, "nthreads", 1)))


def _simulate_group(jobs: list[_Job]) -> list[tuple[str, str, dict]]:
    """``(status, message, metrics)`` per job: one :func:`tdcontrol.simulation.simulate_batch`
    call for the whole group (each of its runs gives the numbers of ``simulate``, bit for
    bit); the metrics are NaN for a run that did not finish."""
    from ..simulation.batch import simulate_batch

    s = jobs[0].settings
    threads = _batch_threads()
    batch = simulate_batch([j.plant for j in jobs], [j.controller for j in jobs],
                           jobs[0].trajectory, duration=s.duration,
                           dt=s.dt, substeps=s.substeps,
                           disturbance=[j.disturbance for j in jobs], noise=jobs[0].noise,
                           seed=[j.seed for j in jobs], velocity=s.velocity,
                           threads=threads, effects=jobs[0].effects, **jobs[0].delays)
    keys = _summary_keys()
    out = []
    for r in range(len(jobs)):
        status = str(batch.status[r])
        if status != "ok":
            # A partial run's metrics cover a shorter, different time span: not comparable.
            out.append((status, batch.message[r], dict.fromkeys(metric_columns(), math.nan)))
            continue
        flat = {f"{key}_j{j + 1}": float(getattr(batch, key)[r, j])
                for key in keys for j in range(batch.n)}
        out.append(("ok", "", flat))
    return out


def run_chunk(specs: Sequence[Mapping]) -> list[dict]:
    """The runner: execute a chunk of runs and return one row per run, in order.

    Every study of tdcontrol (sweeps, the Remark 1 procedure, Optuna trials, Monte Carlo
    batches) executes its runs through this function, in-process or on a Dask worker, so the
    same spec gives the same row wherever it runs. The runs that share their structure (case,
    controller law and delay, duration, sampling, noise) run as one batch
    (:func:`tdcontrol.simulation.simulate_batch`, parallel across runs); each row equals, bit for
    bit, the metrics of ``paper.run(case, controller, seed=seed, **overrides).metrics()``.

    Args:
        specs: run specifications, each a mapping with ``case`` (the paper's 1, 2 or 3, or a
            name of :func:`tdcontrol.cases.available`), ``controller``, ``overrides``
            (keyword arguments of :func:`tdcontrol.paper.run`, or of
            :func:`tdcontrol.cases.load` for a name) and ``seed``; optional ``run``,
            ``point``, ``mc`` indices copied into the row.

    Returns:
        One dict per spec: the indices, ``case``, ``controller``, the overrides, ``seed``, every
        column of :func:`metric_columns` (NaN for a run that did not finish) and ``status``
        (``"ok"``, ``"diverged"``, or ``"invalid"`` for parameters the controller, arm or case
        rejects), ``message``.
    """
    rows: list[dict | None] = [None] * len(specs)
    groups: dict[tuple, list] = {}
    for i, spec in enumerate(specs):
        head = _row_head(spec)
        try:
            job = _build(spec)
        except (ParameterError, ParameterTypeError, ShapeError) as exc:
            rows[i] = {**head, **dict.fromkeys(metric_columns(_joints(spec["case"])), math.nan),
                       "status": "invalid", "message": str(exc)}
            continue
        if isinstance(job, _Single):
            status, message, flat = job.simulate()
            rows[i] = {**head, **flat, "status": status, "message": message}
            continue
        groups.setdefault(job.key, []).append((i, head, job))
    for members in groups.values():
        results = _simulate_group([job for _, _, job in members])
        for (i, head, _), (status, message, flat) in zip(members, results, strict=True):
            rows[i] = {**head, **flat, "status": status, "message": message}
    return rows


def run_specs(specs: Sequence[Mapping], *, chunk_size: int | None = None,
              scheduler: str | None = None, n_workers: int | None = None,
              client=None) -> list[dict]:
    """Execute run specs (see :func:`run_chunk`) and return their rows in the order given.

    With no execution target the specs run here as one chunk; with ``scheduler``,
    ``n_workers`` or ``client`` they are cut into chunks of ``chunk_size`` (default: an even
    split into twice the worker count, 2 when unknown) that run on Dask
    (:func:`tdcontrol.studies.distributed.map_chunks`).
    """
    from . import distributed

    specs = list(specs)
    if not specs:
        return []
    if scheduler is None and n_workers is None and client is None:
        return run_chunk(specs)
    if chunk_size is None:
        parts = 2 * (n_workers or 2)
        chunk_size = max(1, math.ceil(len(specs) / parts))
    chunk_size = v.check_int("run_specs", "chunk_size", chunk_size, lo=1)
    tasks = [(f"tdcontrol-batch-{_digest(specs)[:16]}-{i:06d}", specs[i:i + chunk_size])
             for i in range(0, len(specs), chunk_size)]
    out = dict(distributed.map_chunks(run_chunk, tasks, scheduler=scheduler,
                                      n_workers=n_workers, client=client))
    return [row for key, _ in tasks for row in out[key]]


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()
