"""What the study's report shows, as plain data (:func:`report_document`, rendered by
:func:`tdcontrol.studies.report.render`): the claims, the set-up and one entry per written set.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .._version import __version__
from ..cases import paper
from . import documents
from ._set_writing import _relative
from .claims import PAPER_CONTROLLERS, THRESHOLDS
from .robot_sets import ScenarioSet

__all__ = ["report_entry", "report_document"]


def report_entry(item, paths: Mapping, out) -> dict:
    """What the report shows of one written set (a :class:`RunSet` or :class:`ScenarioSet`):
    its metrics document, its figures (path relative to ``out`` and PNG bytes) and the peak
    torques."""
    figures = {}
    for kind, files in paths.get("figures", {}).items():
        files = list(files)
        shown = next((f for f in files if Path(f).suffix == ".png"), files[0])
        figures[kind] = {"path": _relative(shown, Path(out)),
                         "png": paths.get("png", {}).get(kind)}
    entry = {"title": item.title, "shortened": item.shortened, "duration": item.duration,
             "full_duration": item.full_duration, "document": paths["document"],
             "figures": figures, "peaks": documents.peak_torques(item.results)}
    if isinstance(item, ScenarioSet):
        entry.update(key=item.name, name=item.name, wall_time=item.wall_time,
                     torque_limit=item.torque_limit)
    else:
        entry.update(key=item.key, case=item.case, windows=[list(w) for w in item.windows],
                     charts=documents.chart_series(item.results))
    return entry


def report_document(study, written: Mapping, out) -> dict:
    """Everything the report of ``study`` shows, as plain data
    (:func:`tdcontrol.studies.report.render` renders it): the claims, the set-up and one
    :func:`report_entry` per written set."""
    sets = list(study.sets) + ([study.baseline] if study.baseline is not None else [])
    first = next(iter(sets[0].results.values()))
    tdc = next((rs.results["tdc"].settings["controller"] for rs in sets if "tdc" in rs.results),
               None)
    return {
        "version": __version__, "wall_time": study.wall_time, "duration": study.duration,
        "seed": study.seed, "claims": study.claims, "thresholds": dict(THRESHOLDS),
        "paper_controllers": PAPER_CONTROLLERS, "roles": dict(paper.ROLES),
        "setup": {"dt": first.settings["dt"], "substeps": first.settings["substeps"],
                  "tdc": tdc},
        "sets": [report_entry(rs, written["sets"][rs.key], out) for rs in study.sets],
        "robots": [report_entry(ss, written["robots"][ss.name], out) for ss in study.robots],
        "task_robots": [_task_entry(ts, written["task_robots"][ts.name], out)
                        for ts in study.task_robots],
    }


def _task_entry(task_set, paths: Mapping, out) -> dict:
    """The report entry of a written task-space scenario set: its document and figure."""
    figs = [f for f in paths["figures"] if Path(f).suffix == ".png"] or list(paths["figures"])
    figure = None if not figs else {"path": _relative(figs[0], Path(out)), "png": paths["png"]}
    return {"name": task_set.name, "document": paths["document"], "figure": figure}
