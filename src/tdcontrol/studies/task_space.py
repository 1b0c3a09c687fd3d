"""Task-space scenario sets: every controller of a task-space scenario (``panda-circle``), its
metrics document and its files.

Written by ``reproduce --robots`` beside the joint-space scenarios, and by
``tdcontrol run --robot panda --scenario circle`` for one controller::

    DIR/<key>/<key>-end-effector.png     x, x_d, the distance |x_d - x| and the path
    DIR/<key>/metrics.json, metrics.csv  Cartesian position RMSE [mm] per window
    DIR/<key>/results/<controller>.npz
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from .._version import __version__
from ..cases import scenarios
from ..metrics import position_rmse

__all__ = ["TaskScenarioSet", "run_task_scenarios", "task_scenario_document",
           "write_task_scenario_set"]

Progress = Callable[[str, int, int, str], None]


@dataclass(frozen=True)
class TaskScenarioSet:
    """The runs of one task-space scenario.

    Attributes:
        name: the scenario (``"panda-circle"``).
        results: ``{controller: Result}``, each with ``x``, ``x_d``.
        wall_time: seconds the runs took.
    """

    name: str
    results: dict = field(default_factory=dict)
    wall_time: float = 0.0

    @property
    def spec(self) -> scenarios.TaskScenarioSpec:
        return scenarios.info(self.name)

    @property
    def windows(self) -> dict:
        """``{label: (t0, t1)}`` [s] of the runs (they share them)."""
        first = next(iter(self.results.values()))
        return {k: tuple(w) for k, w in (first.info.scenario or {}).get("windows", {}).items()}


def _task_names(names) -> tuple:
    if names is None:
        return tuple(scenarios.TASK_SCENARIOS)
    return tuple(v.check_choice("run_task_scenarios", "names", n, scenarios.TASK_SCENARIOS)
                 for n in names)


def run_task_scenarios(names: Sequence[str] | None = None,
                       controllers: Sequence[str] | None = None, *,
                       duration: float | None = None, seed: int = 0,
                       progress: Progress | None = None) -> tuple:
    """Simulate task-space scenarios with their controllers (no files are written).

    Args:
        names: task-space scenarios (default: all registered).
        controllers: a subset of each scenario's controllers (default: all of them).
        duration: shortening override [s]: each scenario runs ``min(duration, its length)``.
        seed: the runs' seed.
        progress: called as ``progress("robots", done, total, label)`` after each run.

    Returns:
        One :class:`TaskScenarioSet` per scenario.
    """
    names = _task_names(names)
    plan = []
    for name in names:
        spec = scenarios.info(name)
        chosen = spec.controllers if controllers is None else [
            v.check_choice(f"run_task_scenarios({name!r})", "controllers", c, spec.controllers)
            for c in controllers]
        plan.append((spec, tuple(chosen)))
    total = sum(len(c) for _, c in plan)
    done = 0
    sets = []
    for spec, chosen in plan:
        start = time.perf_counter()
        overrides = {"seed": seed}
        if duration is not None:
            overrides["duration"] = min(float(duration), spec.duration)
        results = {}
        for c in chosen:
            results[c] = spec.run(c, **overrides)
            done += 1
            if progress is not None:
                progress("robots", done, total, f"{spec.name} {c}")
        sets.append(TaskScenarioSet(spec.name, results, time.perf_counter() - start))
    return tuple(sets)


def task_scenario_document(task_set: TaskScenarioSet, *,
                           settings: Mapping | None = None) -> dict:
    """The ``metrics.json`` document of a task-space scenario set: per controller the
    Cartesian position RMSE [mm] per window and over the whole run, the largest torque per
    joint [N m] and the status."""
    windows = task_set.windows
    controllers = {}
    for name, res in task_set.results.items():
        controllers[name] = {
            "controller": res.controller, "status": res.status, "message": res.message,
            "position_rmse_mm": {label: position_rmse(res, w) for label, w in windows.items()},
            "position_rmse_mm_whole_run": position_rmse(res),
            "max_abs_tau": np.abs(res.tau).max(axis=0).tolist(),
            "wall_time": res.wall_time,
        }
    spec = task_set.spec
    return {"format": "tdcontrol.task_scenario_metrics", "tdcontrol_version": __version__,
            "scenario": spec.name, "robot": spec.robot, "title": spec.title,
            "windows": {k: list(w) for k, w in windows.items()},
            "settings": dict(settings or {}), "controllers": controllers}


def _csv(doc: Mapping) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["scenario", "controller", "window", "position_rmse_mm"])
    for name, rec in doc["controllers"].items():
        for label, val in rec["position_rmse_mm"].items():
            writer.writerow([doc["scenario"], name, label, f"{val:.6g}"])
        writer.writerow([doc["scenario"], name, "whole run",
                         f"{rec['position_rmse_mm_whole_run']:.6g}"])
    return buf.getvalue()


def write_task_scenario_set(task_set: TaskScenarioSet, directory, *,
                            formats: Sequence[str] = ("png",), key: str | None = None,
                            settings: Mapping | None = None) -> dict:
    """Write a task-space scenario set into ``directory`` (created): the end-effector figure
    ``<key>-end-effector.<fmt>``, ``metrics.json``, ``metrics.csv`` and
    ``results/<controller>.npz``; ``key`` defaults to the scenario's name.

    Returns:
        ``{"figures": [...], "png": the figure's PNG bytes, "metrics": path, "csv": path,
        "results": [...], "document": doc}``.
    """
    from ..plotting import end_effector_figure, png_bytes, save_figure

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    key = task_set.name if key is None else key
    doc = task_scenario_document(task_set, settings=settings)
    payload = (task_set.results[next(iter(task_set.results))].info.scenario or {}).get(
        "payload_time")
    events = {"payload": payload} if payload is not None and any(
        payload < float(r.t[-1]) for r in task_set.results.values()) else None
    fig = end_effector_figure(task_set.results, title=f"{key}: {task_set.spec.title}",
                              events=events)
    figures = save_figure(fig, out / f"{key}-end-effector", formats)
    png = png_bytes(fig)
    metrics_path = out / "metrics.json"
    _atomic.write_text(metrics_path, json.dumps(doc, indent=2, allow_nan=False))
    csv_path = out / "metrics.csv"
    _atomic.write_text(csv_path, _csv(doc))
    results = [res.save(out / "results" / f"{name}.npz")
               for name, res in task_set.results.items()]
    return {"figures": figures, "png": png, "metrics": metrics_path, "csv": csv_path,
            "results": results, "document": doc}
