"""The columns of a :class:`~tdcontrol.simulation.BatchResult` that record what varied
between its runs: the seed, and every number of the plants' parameters, the controllers'
gains, the disturbances' fields and the initial state that is not the same in every run."""

from __future__ import annotations

import numpy as np

from ..signals import Disturbance

__all__ = ["varied_inputs"]


def varied_inputs(plan) -> dict:
    """The per-run inputs as columns: ``seed``, then every number that differs between the
    runs (plant parameters, controller gains, disturbance fields, initial state), read-only."""
    n_runs = plan.n_runs
    dist = plan.disturbance
    dists = [] if dist is None or isinstance(dist, Disturbance) else list(dist)
    groups = {
        "plant": _per_run_fields(plan.plants, n_runs,
                                 lambda p: p.params() if callable(getattr(p, "params", None))
                                 else {}),
        "controller": _per_run_fields(plan.controllers, n_runs, lambda c: c.params()),
    }
    both = set(groups["plant"]) & set(groups["controller"])
    out = {"seed": np.array([-1 if s is None else s for s in plan.seeds], dtype=np.int64)}
    for group, fields in groups.items():
        for name, col in fields.items():
            out[f"{group}_{name}" if name in both else name] = col
    for name, col in _per_run_fields(dists, n_runs, lambda d: d.to_dict()).items():
        out[f"disturbance_{name}"] = col
    for name, arr in (("q0", plan.q0_all), ("dq0", plan.dq0_all)):
        if n_runs > 1 and not np.all(arr == arr[:1]):
            out[name] = np.array(arr)
    for arr in out.values():
        arr.setflags(write=False)
    return out


def _per_run_fields(items: list, n_runs: int, describe) -> dict:
    """``{field: (n_runs,) or (n_runs, k) array}`` of the numeric fields of ``describe(item)``
    (nested dicts and lists of dicts flattened as ``a_b``, ``parts_0_amplitude``) that differ
    between the runs; nothing for a shared item."""
    if len(items) <= 1 or n_runs <= 1:
        return {}
    seen = {}
    rows = []
    for item in items:
        key = id(item)
        if key not in seen:
            try:
                seen[key] = _numeric_fields(describe(item))
            except Exception:  # noqa: BLE001 - a description is a convenience, never fatal
                seen[key] = {}
        rows.append(seen[key])
    out = {}
    for name in rows[0]:
        values = [row.get(name) for row in rows]
        if any(x is None for x in values):
            continue
        size = _size(values[0])
        try:
            if all(_size(x) == size for x in values):
                col = np.array(values, dtype=float)
            else:  # a scalar beside a per-joint list is that value on every joint
                col = np.array(np.broadcast_arrays(*[np.asarray(x, dtype=float)
                                                     for x in values]))
        except ValueError:
            continue
        if col.ndim > 2 or np.array_equal(col, np.broadcast_to(col[:1], col.shape),
                                          equal_nan=True):
            continue
        out[name] = col
    return out


def _numeric_fields(doc, name: str = "") -> dict:
    """The numbers (scalars and flat lists) of a JSON-able description, by flattened name
    (nested dicts and lists of dicts as ``a_b``, ``parts_0_amplitude``)."""
    kind = type(doc)
    if kind is dict or (kind in (list, tuple) and doc and type(doc[0]) is dict):
        out = {}
        for key, value in (doc.items() if kind is dict else enumerate(doc)):
            out.update(_numeric_fields(value, f"{name}_{key}" if name else str(key)))
        return out
    if not name or doc is None or kind in (bool, str, np.bool_):
        return {}
    if kind is float or kind is int:  # the common cases, without numpy's overhead
        return {name: float(doc)}
    if kind is list and all(type(x) is float for x in doc):
        return {name: doc}
    try:
        arr = np.asarray(doc)
    except ValueError:  # ragged
        return {}
    if arr.dtype.kind in "iuf" and arr.ndim <= 1:
        return {name: arr.astype(float).tolist()}
    return {}

def _size(x) -> int:
    """The length of a field's value: -1 for a scalar."""
    return len(x) if isinstance(x, list) else -1
