"""Metric documents: what a set of runs (a paper case, a robot scenario) writes as
``metrics.json`` and ``metrics.csv``, built the same way for both.

A *record* is one run's metrics (:func:`tdcontrol.metrics.summary`, errors [rad], torques
[N m], one value per joint, NaN written as null) with its ``status``, ``message`` and ``role``,
plus ``saturation_fraction`` per joint when the runs have a torque limit. A *document* is::

    {"case": 1 | None, "label": "case1" | "panda-payload", ["scenario", "title",]
     "settings": {...what the runs share, the windows, each controller's parameters...},
     "controllers": {name: record}, "tdcontrol_version": "..."}

and :func:`metrics_rows` flattens it into the long table of ``metrics.csv``. Documents are
plain JSON-able data: the report (:mod:`tdcontrol.studies.report`) renders and ranks them
without seeing a single :class:`~tdcontrol.Result`.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from .. import metrics as _metrics
from .._version import __version__
from ..cases import paper, scenarios
from ..errors import ParameterError

__all__ = ["min_max_downsample", "chart_series", "record", "set_document", "scenario_document",
           "metrics_rows", "CSV_COLUMNS",
           "write_csv", "dump_json", "write_numbers", "peak_torques"]

#: Columns of ``metrics.csv``.
CSV_COLUMNS = ("set", "case", "noise_variant", "controller", "metric", "window", "joint",
               "value", "unit")


def record(result, windows, *, role: str = "", saturation: bool = False) -> dict:
    """One run's record: status, message, :func:`tdcontrol.metrics.summary` over ``windows``
    (those the run reaches), with ``saturation`` also ``saturation_fraction``
    (:func:`tdcontrol.metrics.saturation_fraction`), and its ``role``.

    Args:
        result: a :class:`~tdcontrol.Result`.
        windows: ``{label: (t0, t1)}`` or a sequence of ``(t0, t1)`` [s].
        role: what the controller stands for in the tables.
        saturation: add the share of samples at the torque limit, per joint.
    """
    t_end = result.t[-1] if result.t.size else 0.0
    if isinstance(windows, Mapping):
        usable = {k: w for k, w in windows.items() if w[0] < t_end - 1e-12}
    else:
        usable = [w for w in windows if result.t.size and w[0] < t_end - 1e-12]
    rec = {"status": result.status, "message": result.message}
    rec.update(_metrics.summary(result, windows=usable))
    if saturation:
        rec["saturation_fraction"] = _metrics.saturation_fraction(result).tolist()
    rec["role"] = role
    return rec


def _check_results(owner: str, results) -> None:
    if not isinstance(results, Mapping) or not results:
        raise ParameterError(f"{owner}.results must be a non-empty mapping controller -> "
                             f"Result, got {v.fmt(results)}", owner=owner, name="results")


def set_document(results: Mapping, *, label: str, windows, roles: Mapping | None = None,
                 settings: Mapping | None = None) -> dict:
    """The ``metrics.json`` document of the runs of one paper case (or run file).

    Args:
        results: ``{controller: Result}``; they share everything but the controller.
        label: the set's name (``"case1"``, ``"case2-noiseB"``, a run file's label).
        windows: the zoom windows ``((t0, t1), ...)`` [s], labelled ``"t0-t1"``.
        roles: controller -> what it stands for (default: the paper's, ``paper.ROLES``).
        settings: entries added to the document's settings (``noise_variant``, ``shortened``,
            ``command``...).
    """
    _check_results("set_document", results)
    first = next(iter(results.values()))
    shared = {k: val for k, val in first.settings.items() if k != "controller"}
    shared.update(first.info.to_dict())
    shared["label"] = label
    shared["windows"] = {f"{t0:g}-{t1:g}": [t0, t1] for t0, t1 in windows}
    shared["controllers"] = {c: r.settings.get("controller", {}) for c, r in results.items()}
    shared.update(settings or {})
    roles = paper.ROLES if roles is None else roles
    records = {c: record(r, windows, role=roles.get(c, "")) for c, r in results.items()}
    return {"case": first.info.case, "label": label, "settings": shared,
            "controllers": records, "tdcontrol_version": __version__}


def scenario_document(results: Mapping, name: str, *, roles: Mapping | None = None,
                      settings: Mapping | None = None) -> dict:
    """The ``metrics.json`` document of a robot scenario's runs, in the schema of
    :func:`set_document` plus ``scenario`` and ``title``.

    Records carry ``saturation_fraction`` (per joint, against the scenario's torque limit);
    the windows are the scenario's ``"before payload"`` and ``"after payload"``; ``settings``
    holds the scenario's settings under ``scenario`` and ``M_bar`` with its TDE condition
    under ``tde``. ``roles`` defaults to the scenarios' (``scenarios.ROLES``).

    Raises:
        ParameterError: no results, or results of another scenario.
    """
    owner = "scenario_document"
    _check_results(owner, results)
    for key, res in results.items():
        got = (res.info.scenario or {}).get("name")
        if got != name:
            raise ParameterError(f"{owner}.results[{key!r}] is a run of scenario {got!r}, "
                                 f"not {name!r}", owner=owner, name="results", value=got)
    first = next(iter(results.values()))
    scen = first.info.scenario
    windows = {k: tuple(w) for k, w in scen["windows"].items()}
    shared = {k: val for k, val in first.settings.items() if k != "controller"}
    shared["scenario"] = scen
    shared["tde"] = next((r.info.tde for r in results.values() if r.info.tde), None)
    shared["label"] = name
    shared["windows"] = {k: list(w) for k, w in windows.items()}
    shared["controllers"] = {c: r.settings.get("controller", {}) for c, r in results.items()}
    shared.update(settings or {})
    roles = scenarios.ROLES if roles is None else roles
    records = {c: record(r, windows, role=roles.get(c, ""), saturation=True)
               for c, r in results.items()}
    return {"scenario": name, "label": name, "case": None, "title": scen.get("title", name),
            "settings": shared, "controllers": records, "tdcontrol_version": __version__}


def metrics_rows(document: Mapping) -> list[dict]:
    """The long-table rows of a ``metrics.json`` document: one per controller x metric
    (x window) x joint, with the columns of :data:`CSV_COLUMNS`; ``value`` is empty for NaN
    and ``unit`` comes from the metric table (:func:`tdcontrol.metrics.unit`)."""
    rows = []
    settings = document["settings"]
    variant = settings.get("noise_variant") or (settings.get("scenario") or {}).get(
        "noise_variant")
    case = document["case"]
    base = {"set": document.get("label", f"case{case}"), "case": "" if case is None else case,
            "noise_variant": variant or ""}
    for name, rec in document["controllers"].items():
        for metric, values in rec.items():
            if metric in ("status", "message", "role"):
                continue
            per_window = values.items() if metric == "windows" else [("", values)]
            for window, vals in per_window:
                for j, val in enumerate(vals):
                    rows.append({**base, "controller": name, "metric": metric,
                                 "window": window, "joint": j + 1,
                                 "value": "" if val is None else repr(float(val)),
                                 "unit": _metrics.unit(metric)})
    return rows


def write_csv(path: Path, rows: list[dict]) -> None:
    """``rows`` (:func:`metrics_rows`) as ``metrics.csv``, atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    _atomic.write_text(path, buf.getvalue())


def dump_json(obj) -> str:
    """JSON as every document of tdcontrol is written: indented, NaN refused."""
    return json.dumps(obj, indent=2, allow_nan=False) + "\n"


def write_numbers(out: Path, document: Mapping, results: Mapping) -> dict:
    """``metrics.json``, ``metrics.csv`` and ``results/<controller>.npz`` of one set, in
    ``out``; returns the paths (figures are added by the caller)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {"metrics": out / "metrics.json", "csv": out / "metrics.csv", "results": {},
             "figures": {}, "png": {}}
    _atomic.write_text(paths["metrics"], dump_json(document))
    write_csv(paths["csv"], metrics_rows(document))
    for name, res in results.items():
        paths["results"][name] = res.save(out / "results" / f"{name}.npz")
    return paths


def peak_torques(results: Mapping) -> dict:
    """``max |tau|`` per joint [N m] of every run (NaN for a run without samples)."""
    out = {}
    for name, res in results.items():
        out[name] = ([float(abs(res.tau[:, j]).max()) for j in range(res.n)] if res.t.size
                     else [math.nan] * res.n)
    return out


def min_max_downsample(t, y, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` reduced to at most ``2 columns`` points without losing a peak: the samples
    are cut into ``columns`` consecutive groups (one per pixel column of a chart) and each
    group keeps its smallest and its largest value, in time order.

    Args:
        t: sample times [s], shape (N,).
        y: values, shape (N,); NaN samples are ignored (a group of NaN only is dropped).
        columns: the number of groups, >= 1.

    Returns:
        ``(t_kept, y_kept)``, the original arrays when ``N <= 2 columns``.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if t.size <= 2 * columns:
        return t, y
    per = -(-t.size // columns)  # samples per group, rounded up
    pad = per * columns - t.size
    yy = np.concatenate([y, np.full(pad, np.nan)]).reshape(columns, per)
    keep = np.isfinite(yy).any(axis=1)
    filled = np.where(np.isfinite(yy), yy, 0.0)
    lo = np.where(np.isfinite(yy), filled, np.inf).argmin(axis=1)
    hi = np.where(np.isfinite(yy), filled, -np.inf).argmax(axis=1)
    base = np.arange(columns) * per
    idx = np.sort(np.stack([base + lo, base + hi], axis=1)[keep], axis=1).ravel()
    idx = idx[np.concatenate([[True], np.diff(idx) > 0])]
    return t[idx], y[idx]


def _rounded(values) -> list:
    # Five significant digits: a chart's pixel needs far fewer, and the report stays small.
    return [None if not math.isfinite(v) else float(f"{v:.5g}") for v in values.tolist()]


def chart_series(results: Mapping, columns: int = 800) -> list[dict]:
    """The time series a report charts for a set of runs: per joint, the tracking error
    ``e = q_d - q`` [deg] and the torque ``tau`` [N m] of every controller, each reduced by
    :func:`min_max_downsample` to ``columns`` pixel columns.

    Returns:
        ``[{"id", "title", "unit", "series": {controller: {"t": [...], "y": [...]}}}, ...]``,
        errors of every joint first, then torques.
    """
    first = next(iter(results.values()))
    n = first.q.shape[1]
    out = []
    for signal, title, unit, get in (
            ("error", "tracking error e = q_d - q", "deg",
             lambda r, j: np.rad2deg(np.asarray(r.error)[:, j])),
            ("tau", "torque tau", "N m", lambda r, j: np.asarray(r.tau)[:, j])):
        for j in range(n):
            series = {}
            for name, res in results.items():
                tt, yy = min_max_downsample(res.t, get(res, j), columns)
                series[name] = {"t": _rounded(tt), "y": _rounded(yy)}
            out.append({"id": f"{signal}{j + 1}", "title": f"joint {j + 1}: {title}",
                        "unit": unit, "series": series})
    return out
