"""Which controller tracks best: the ranking of a scenario's controllers by their RMSE over
all joints, per window (:func:`scenario_winners`), read from its ``metrics.json`` document.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["rms_over_joints", "rmse_columns", "rmse_values", "scenario_winners"]


def rms_over_joints(values) -> float | None:
    """RMS over the joints of per-joint RMSEs (the RMSE of every joint's error together), or
    None when a joint has no value."""
    if values is None or not len(values) or any(x is None for x in values):
        return None
    return math.sqrt(sum(x * x for x in values) / len(values))


def rmse_columns(document: Mapping) -> list[tuple[str, str, list | None]]:
    """The RMSE windows a document ranks by: ``(label, key, span)`` for the whole run, after
    the start-up (``t >= 1 s``) and each named window (span ``[t0, t1]`` [s])."""
    windows = document["settings"].get("windows", {})
    columns = [("whole run", "rmse", None), ("t >= 1 s", "rmse_after_1s", None)]
    return columns + [(w, w, list(span)) for w, span in windows.items()]


def rmse_values(rec: Mapping, key: str, span) -> list | None:
    """A record's per-joint RMSE in one of :func:`rmse_columns` (None where it has none)."""
    return rec.get("windows", {}).get(key) if span is not None else rec.get(key)


def scenario_winners(document: Mapping) -> list[dict]:
    """Rank the controllers of a scenario's ``metrics.json`` document in each window.

    The measure is the RMSE over all joints together (the RMS of the per-joint RMSEs) [rad],
    over the whole run, after the start-up (``t >= 1 s``, when the run is longer) and in each
    metric window (``"before payload"``, ``"after payload"``). A controller without a value
    (a diverged run, a window it does not reach) is left out of that window's ranking.

    Returns:
        One entry per window: ``{"window": label, "span": [t0, t1] or None, "ranking":
        [[controller, rmse], ...] (best first), "winner", "runner_up" (or None),
        "ratio" (runner-up over winner, or None), "joints_won": {controller: joints where it
        has the smallest RMSE}, "n_joints", "left_out": [controllers without a value]}``.
    """
    recs = document["controllers"]
    out = []
    for label, key, span in rmse_columns(document):
        values = {c: rmse_values(rec, key, span) for c, rec in recs.items()}
        overall = {c: rms_over_joints(vals) for c, vals in values.items()}
        ranked = sorted((c for c, x in overall.items() if x is not None), key=overall.get)
        if not ranked:
            continue
        n = len(values[ranked[0]])
        won = dict.fromkeys(ranked, 0)
        for j in range(n):
            won[min(ranked, key=lambda c, j=j: values[c][j])] += 1
        best, second = ranked[0], ranked[1] if len(ranked) > 1 else None
        ratio = None
        if second is not None and overall[best] > 0.0:
            ratio = overall[second] / overall[best]
        out.append({"window": label, "span": span,
                    "ranking": [[c, overall[c]] for c in ranked], "winner": best,
                    "runner_up": second, "ratio": ratio, "joints_won": won, "n_joints": n,
                    "left_out": [c for c in recs if overall[c] is None]})
    return out
