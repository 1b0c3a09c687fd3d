"""What the two tuning procedures share (:mod:`~tdcontrol.studies.remark1` and the Optuna
study of :mod:`~tdcontrol.studies.tuning`): the performance and chattering measures of one run,
where the runs execute, and the tables and run files they write.

**Performance** is a named objective of one run, merged over the joints by
:func:`tdcontrol.runner.combined_metric`. The default, ``"rmse"``, is the root mean square of the
tracking error over both joints and every sample, ``sqrt((RMSE_1^2 + RMSE_2^2) / 2)`` [rad]; any
name of :data:`OBJECTIVES` may replace it. A run that diverges has an infinite objective.
The **chattering** measure is the torque's total variation summed over the joints [N m]
(:func:`tdcontrol.metrics.torque_total_variation`): it grows with every switch of the torque.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from ..cases import paper
from ..controllers import registry
from ..errors import ParameterError
from . import distributed, runner

__all__ = ["OBJECTIVES", "objective_value", "chatter_value", "run_config", "write_run_config"]

#: Objectives by name: a per-joint metric of :func:`tdcontrol.metrics.summary` merged over the
#: joints (:func:`tdcontrol.runner.combined_metric`).
OBJECTIVES = ("rmse", "rmse_after_1s", "max_abs_error", "iae", "ise", "itae")


# -- objectives ---------------------------------------------------------------------------------

def _finite_metric(row: Mapping, metric: str) -> float:
    """``metric`` of one run merged over the joints; ``inf`` when the run did not finish or
    the value is not finite."""
    if row.get("status") != "ok":
        return math.inf
    value = runner.combined_metric(row, metric)
    return value if math.isfinite(value) else math.inf


def objective_value(row: Mapping, objective: str = "rmse") -> float:
    """The performance of one run (a row of the runner): the named metric merged over the
    joints, ``inf`` when the run did not finish (status other than ``"ok"``)."""
    objective = v.check_choice("objective_value", "objective", objective, OBJECTIVES)
    return _finite_metric(row, objective)


def chatter_value(row: Mapping) -> float:
    """The chattering measure of one run: total variation of the torque summed over the
    joints [N m]; ``inf`` when the run did not finish."""
    return _finite_metric(row, "tau_total_variation")


# -- where the runs execute, and the checks both procedures make ---------------------------------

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


def _check_any_case(owner: str, case) -> int | str:
    """The paper's case number (1, 2, 3) or a case name of the catalogue
    (:func:`tdcontrol.cases.available`)."""
    from ..cases import catalogue

    if isinstance(case, str):
        return v.check_choice(owner, "case", case, catalogue.available())
    return _check_case(owner, case)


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



# -- run-config output --------------------------------------------------------------------------

def run_config(controller: str, params: Mapping, *, case: int = 1) -> dict:
    """The run-file document (:mod:`tdcontrol.cases.run_files`) that runs ``controller`` with
    ``params`` on ``case``: ``{"case": 1, "controller": {"name": ..., <params>}}``."""
    name = v.check_choice("run_config", "controller", controller, tuple(registry.CONTROLLERS))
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

