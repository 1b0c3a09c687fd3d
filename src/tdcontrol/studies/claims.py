"""The paper's three claims, judged on the numbers of a study (:func:`evaluate_claims`).

Each claim is one :class:`Claim` of :data:`CLAIMS`: its statement, the sentences that say which
of its parts hold, and the function that judges it on a run set. Nothing is tuned: the
thresholds are fixed in :data:`THRESHOLDS`, and every verdict comes with the numbers behind it
(``claims.json``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..cases import paper
from ..controllers import registry
from .documents import record

__all__ = ["THRESHOLDS", "evaluate_claims", "PAPER_CONTROLLERS", "claims_file", "UNITS",
           "UNIT_KEYS", "Claim", "CLAIMS"]

#: The three controllers the paper compares; its claims are about these.
PAPER_CONTROLLERS = registry.names(role="paper")

#: The thresholds the claims are judged by (see :func:`evaluate_claims`).
THRESHOLDS = {
    # claim 1: "tracks well" = RMSE over t >= 1 s below this, per joint [deg]
    "track_well_deg": 1.0,
    # claim 2: K_hat must rise within this time after a start-up / reversal / corner [s]
    "event_window": 1.0,
    # claim 2: K_hat "falls back" when it gives back at least this share of its rise above
    # K_min before the next event
    "fall_back_share": 0.5,
    # claim 2: tolerance of the bound check [rad/s^2]
    "bound_tolerance": 1e-9,
    # claim 3: "bounded" = max |tau| with noise at most this times the noise-free max |tau|
    "bounded_factor": 2.0,
    # claim 3: "chattering" = torque total variation above this times the noise-free one
    "chatter_factor": 10.0,
    # claim 3: "noisy" = torque total variation at least this times the noise-free one
    "noisy_factor": 2.0,
}


def _reference_events(t: np.ndarray, dq_d: np.ndarray, ddq_max: float) -> list[float]:
    """Start-up (t = 0), velocity reversals and corners (velocity jumps) of the reference."""
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    events = [0.0]
    jump = np.abs(np.diff(dq_d, axis=0))
    corner = np.any(jump > max(1e-3, 10.0 * dt * ddq_max), axis=1)
    events += [float(t[k + 1]) for k in np.flatnonzero(corner)]
    for j in range(dq_d.shape[1]):
        sign = 0.0
        for k in np.flatnonzero(np.abs(dq_d[:, j]) > 1e-9):
            sk = math.copysign(1.0, dq_d[k, j])
            if sign and sk != sign:
                events.append(float(t[k]))
            sign = sk
    merged = []
    for te in sorted(events):
        if not merged or te - merged[-1] > 0.05:
            merged.append(te)
    # An event at the very end cannot show a response.
    return [te for te in merged if te < t[-1] - 0.1]


def _verdict(parts: list[bool]) -> str:
    if all(parts):
        return "holds"
    if any(parts):
        return "partly holds"
    return "does not hold"


def _claim1(rs, clean=None) -> dict:
    res = {c: rs.results[c] for c in PAPER_CONTROLLERS if c in rs.results}
    if "antsm" not in res or len(res) < 2:
        return {"verdict": "not evaluated",
                "reason": "needs antsm and at least one of cntsm, ntsm"}
    thr = math.radians(THRESHOLDS["track_well_deg"])
    recs = {c: record(r, rs.windows) for c, r in res.items()}
    key = "rmse_after_1s" if rs.duration > 1.0 + 1e-9 else "rmse"
    well = {c: [x is not None and x < thr for x in recs[c][key]] for c in res}
    tracks_well = all(all(flags) for flags in well.values())
    comparisons, wins = [], 0
    for metric, label in [("rmse", "whole run")] + [(w, w) for w in recs["antsm"]["windows"]]:
        for j in range(rs.results["antsm"].n):
            def val(c, metric=metric, j=j):
                x = recs[c]["rmse"][j] if metric == "rmse" else recs[c]["windows"][metric][j]
                return math.inf if x is None else x
            others = {c: val(c) for c in res if c != "antsm"}
            best_other = min(others, key=others.get)
            win = val("antsm") < others[best_other]
            wins += win
            comparisons.append({"what": label, "joint": j + 1, "antsm": val("antsm"),
                                "best_other": best_other, "best_other_value": others[best_other],
                                "antsm_smallest": bool(win)})
    smallest = wins == len(comparisons)
    extras = {}
    for c in registry.names(tag="extra"):
        if c in rs.results:
            r = record(rs.results[c], rs.windows)
            extras[c] = {"rmse": r["rmse"], "antsm_smaller": [
                a is not None and b is not None and a < b
                for a, b in zip(recs["antsm"]["rmse"], r["rmse"], strict=True)]}
    return {
        "verdict": _verdict([tracks_well, smallest]),
        "tracks_well": tracks_well, "antsm_smallest": smallest,
        "rmse_used_for_tracking": key,
        "rmse_deg": {c: [None if x is None else math.degrees(x) for x in recs[c][key]]
                     for c in res},
        "comparisons": comparisons, "wins": wins, "n_comparisons": len(comparisons),
        "extra_controllers": extras,
    }


def _claim2(rs, clean=None) -> dict:
    if "antsm" not in rs.results:
        return {"verdict": "not evaluated", "reason": "needs antsm"}
    r = rs.results["antsm"]
    ctrl = r.settings.get("controller", {})
    K = np.asarray(r.K_hat, dtype=float)
    s = np.abs(np.asarray(r.s, dtype=float))
    n = K.shape[1]
    K_min = np.broadcast_to(np.asarray(ctrl.get("K_min", np.nan), dtype=float), (n,))
    K_max = np.broadcast_to(np.asarray(ctrl.get("K_max", np.nan), dtype=float), (n,))
    Delta = np.broadcast_to(np.asarray(ctrl.get("Delta", np.nan), dtype=float), (n,))
    tol = THRESHOLDS["bound_tolerance"]
    within = bool(np.all(K >= K_min - tol) and np.all(K <= K_max + tol))
    t = r.t
    _, _, ddq = paper.trajectory(rs.case).sample(t)
    events = _reference_events(t, np.asarray(r.dq_d), float(np.max(np.abs(ddq))))
    horizon = THRESHOLDS["event_window"]
    share = THRESHOLDS["fall_back_share"]
    rows, rises, falls = [], 0, 0
    for i, te in enumerate(events):
        t_next = events[i + 1] if i + 1 < len(events) else float(t[-1]) + 1e-12
        k0 = int(np.searchsorted(t, te - 1e-12))
        win = (t >= te - 1e-12) & (t <= min(te + horizon, t_next) + 1e-12)
        seg = (t >= te - 1e-12) & (t < t_next)
        row = {"t": te, "joints": []}
        for j in range(n):
            K0 = float(K[k0, j])
            peak_idx = np.flatnonzero(win)[int(np.argmax(K[win, j]))]
            peak = float(K[peak_idx, j])
            at_max = K0 >= K_max[j] - tol
            rose = bool(peak > K0 + tol)
            after = seg & (t >= t[peak_idx])
            low = float(K[after, j].min()) if after.any() else peak
            rise_size = peak - float(K_min[j])
            fell = bool(rose and rise_size > tol and peak - low >= share * rise_size)
            rises += rose
            falls += fell
            row["joints"].append({"joint": j + 1, "K_at_event": K0, "peak": peak,
                                  "lowest_after_peak": low, "already_at_K_max": bool(at_max),
                                  "rises": rose, "falls_back": fell})
        rows.append(row)
    n_checks = len(events) * n
    incr = np.diff(K, axis=0) > tol
    decr = np.diff(K, axis=0) < -tol
    big = s[:-1] > Delta
    up_when_large = float(np.mean(big[incr])) if incr.any() else None
    small_room = (~big) & (K[:-1] > K_min + tol)
    down_when_small = float(np.mean(decr[small_room])) if small_room.any() else None
    rises_ok = rises == n_checks
    falls_ok = rises > 0 and falls == rises
    return {
        "verdict": _verdict([within, rises_ok, falls_ok]),
        "within_bounds": within, "rises_at_every_event": rises_ok,
        "falls_back_after_every_rise": falls_ok,
        "K_min": K_min.tolist(), "K_max": K_max.tolist(), "Delta": Delta.tolist(),
        "K_hat_min": K.min(axis=0).tolist(), "K_hat_max": K.max(axis=0).tolist(),
        "events": rows, "n_event_checks": n_checks, "rises": rises, "falls_back": falls,
        "share_of_time_at_K_max": np.mean(K >= K_max - tol, axis=0).tolist(),
        "share_of_time_in_top_tenth": np.mean(K >= K_max - 0.1 * (K_max - K_min) - tol,
                                              axis=0).tolist(),
        "share_of_time_at_K_min": np.mean(K <= K_min + tol, axis=0).tolist(),
        "share_of_time_s_above_Delta": np.mean(s > Delta, axis=0).tolist(),
        "increases_with_s_above_Delta": up_when_large,
        "decreases_when_s_below_Delta": down_when_small,
    }


def _claim3(rs, clean) -> dict:
    if clean is None:
        return {"verdict": "not evaluated", "reason": "needs the noise-free case-1 runs"}
    names = [c for c in PAPER_CONTROLLERS if c in rs.results and c in clean.results]
    if not names:
        return {"verdict": "not evaluated", "reason": "needs the paper's controllers"}
    extra = [c for c in registry.names(tag="extra", model_free=True)
             if c in rs.results and c in clean.results]
    per = {}
    for c in names + extra:
        noisy, ref = rs.results[c], clean.results[c]
        n_len = min(noisy.t.size, ref.t.size)
        tau_n = np.asarray(noisy.tau, dtype=float)
        tau_c = np.asarray(ref.tau, dtype=float)[:n_len]
        peak_n = np.max(np.abs(tau_n), axis=0)
        peak_c = np.max(np.abs(tau_c), axis=0)
        tv_n = np.sum(np.abs(np.diff(tau_n, axis=0)), axis=0)
        tv_c = np.sum(np.abs(np.diff(tau_c, axis=0)), axis=0)
        finite = bool(noisy.ok and np.all(np.isfinite(tau_n)))
        with np.errstate(divide="ignore", invalid="ignore"):
            peak_ratio = peak_n / peak_c
            tv_ratio = tv_n / tv_c
        per[c] = {
            "max_abs_tau": peak_n.tolist(), "max_abs_tau_noise_free": peak_c.tolist(),
            "peak_ratio": peak_ratio.tolist(),
            "total_variation": tv_n.tolist(), "total_variation_noise_free": tv_c.tolist(),
            "tv_ratio": tv_ratio.tolist(),
            "noisy": bool(np.all(tv_ratio >= THRESHOLDS["noisy_factor"])),
            "bounded": bool(finite and np.all(peak_ratio <= THRESHOLDS["bounded_factor"])),
            "no_chattering": bool(np.all(tv_ratio <= THRESHOLDS["chatter_factor"])),
            "paper_controller": c in names,
        }
    noisy = all(per[c]["noisy"] for c in names)
    bounded = all(per[c]["bounded"] for c in names)
    calm = all(per[c]["no_chattering"] for c in names)
    return {"verdict": _verdict([noisy, bounded, calm]), "torque_noisy": noisy,
            "bounded": bounded, "no_chattering": calm, "controllers": per}



@dataclass(frozen=True)
class Claim:
    """One claim of the paper: what it says and how it is judged.

    Attributes:
        id: its number (1-3). text: the statement, as the report and ``claims.json`` quote it.
        evaluate: ``evaluate(run_set, clean)`` -> its verdict on one run set (``clean``: the
            noise-free case-1 set, or None), ``{"verdict", <flags and numbers>}``.
        parts: per part, ``(flag in the verdict, what is true when the part holds, what is
            true when it fails)``. Each sentence states a fact, never a negated claim, so that
            it cannot be read as its opposite.
        cases: the cases it concerns (None: every case).
    """

    id: int
    text: str
    evaluate: Callable[..., dict]
    parts: tuple
    cases: tuple | None = None

    def concerns(self, case: int) -> bool:
        return self.cases is None or case in self.cases


#: The paper's claims, in order.
CLAIMS = (
    Claim(1, "All three controllers track well and the proposed one (ANTSM) has the smallest "
             "errors in all three cases.", _claim1, (
              ("tracks_well", "all three of the paper's controllers track within the "
                              "threshold",
               "not all three of the paper's controllers track within the threshold"),
              ("antsm_smallest", "ANTSM has the smallest errors among the paper's three in "
                                 "every comparison",
               "ANTSM does not have the smallest errors among the paper's three in every "
               "comparison"))),
    Claim(2, "K_hat rises when the errors grow (start-up, velocity reversals, corners), falls "
             "back when they are small, and stays within [K_min, K_max].", _claim2, (
              ("within_bounds", "K_hat stays within [K_min, K_max]",
               "K_hat leaves [K_min, K_max]"),
              ("rises_at_every_event", "K_hat rises at every start-up, reversal and corner",
               "K_hat misses a rise at some start-up, reversal or corner"),
              ("falls_back_after_every_rise", "K_hat falls back after every rise",
               "K_hat stays high after some rise"))),
    Claim(3, "With measurement noise the torque is noisy but bounded, without chattering.",
          _claim3, (
              ("torque_noisy", "the torque is noisy", "the torque is not noisy"),
              ("bounded", "the torque stays bounded", "the torque is not bounded"),
              ("no_chattering", "the torque does not chatter", "the torque chatters")),
          cases=(2,)),
)
#: The claims by id.
CLAIM_BY_ID = {claim.id: claim for claim in CLAIMS}


def evaluate_claims(study) -> dict:
    """Judge the paper's three claims on the numbers of ``study`` (a
    :class:`~tdcontrol.studies.reproduce.Study`: its run sets, each with its case, windows and
    results), per case and noise variant.

    1. *All three controllers track well and the proposed one has the smallest errors*:
       "tracks well" means an RMSE over t >= 1 s below ``THRESHOLDS["track_well_deg"]`` on
       every joint for ``antsm``, ``cntsm`` and ``ntsm``; "smallest" means ``antsm`` has a
       smaller RMSE than both others on every joint, over the whole run and in every zoom
       window.
    2. *K_hat rises when errors grow (start-up, reversals, corners), falls back when they are
       small, and stays within [K_min, K_max]*: at t = 0 and at every reversal or corner of the
       reference, K_hat must rise within ``event_window`` s; after each rise it must give back
       at least ``fall_back_share`` of its rise above K_min before the next event; every
       sample must lie within the bounds. Also reported: the share of K_hat increases that
       happen with ``|s| > Delta`` (the law's trigger) and the time K_hat spends at K_max.
    3. *With noise the torque is noisy but bounded, without chattering* (case 2 only, against
       the noise-free case 1 with the same controller). The measure of how much the torque
       oscillates is its total variation ``TV = sum_k |tau[k+1] - tau[k]|`` per joint, taken
       relative to the noise-free run: "noisy" = TV ratio at least ``noisy_factor``;
       "without chattering" = TV ratio at most ``chatter_factor`` (noise that merely shows in
       the torque raises its TV a few times; switching between the bounds of the reaching
       law at the sample rate raises it by orders of magnitude); "bounded" = a finite run with
       max |tau| at most ``bounded_factor`` times the noise-free max |tau|. Judged on
       ``antsm``, ``cntsm``, ``ntsm`` (``tdc`` is reported alongside).

    A claim *holds* when every part holds, *partly holds* when some do, and *does not hold*
    when none does. Nothing is tuned: the thresholds are fixed in ``THRESHOLDS``.

    Returns:
        ``{"thresholds": ..., "claims": [{"id", "text", "verdicts": {set key: {...}}}]}``.
    """
    clean = None
    for rs in (*study.sets, study.baseline):
        if rs is not None and rs.case == 1:
            clean = rs
    claims = [{"id": claim.id, "text": claim.text, "verdicts": {}} for claim in CLAIMS]
    for rs in study.sets:
        for claim, out in zip(CLAIMS, claims, strict=True):
            if claim.concerns(rs.case):
                out["verdicts"][rs.key] = claim.evaluate(rs, clean)
    return {"thresholds": dict(THRESHOLDS), "shortened": any(rs.shortened for rs in study.sets),
            "claims": claims}


#: What the suffix of a key of ``claims.json`` says about the numbers under it.
UNITS = {"_rad": "rad", "_deg": "deg", "_s": "s", "_Nm": "N m", "_rad_s2": "rad/s^2"}

#: The keys of :func:`evaluate_claims` that carry a unit, and their names in ``claims.json``
#: (the unit as a suffix, see :data:`UNITS`). Every other number is dimensionless: a count
#: (``wins``, ``rises``), a share of samples or events (``share_*``, ``increases_*``), a ratio
#: of two quantities of the same unit (``*_ratio``, ``*_factor``) or an index (``id``,
#: ``joint``).
UNIT_KEYS = {
    "antsm": "antsm_rad", "best_other_value": "best_other_value_rad", "rmse": "rmse_rad",
    "K_min": "K_min_rad_s2", "K_max": "K_max_rad_s2", "Delta": "Delta_rad",
    "K_hat_min": "K_hat_min_rad_s2", "K_hat_max": "K_hat_max_rad_s2", "t": "t_s",
    "K_at_event": "K_at_event_rad_s2", "peak": "peak_rad_s2",
    "lowest_after_peak": "lowest_after_peak_rad_s2",
    "max_abs_tau": "max_abs_tau_Nm", "max_abs_tau_noise_free": "max_abs_tau_noise_free_Nm",
    "total_variation": "total_variation_Nm",
    "total_variation_noise_free": "total_variation_noise_free_Nm",
    "event_window": "event_window_s", "bound_tolerance": "bound_tolerance_rad_s2",
}


def _with_units(value, parent: str = ""):
    """``value`` with the keys of :data:`UNIT_KEYS` renamed, at every depth. Keys under a key
    that already names its unit (``rmse_deg: {controller: [...]}``) are names, kept; the one
    controller name that is the key of a number, ``antsm`` in claim 1's ``comparisons``, is
    renamed there only."""
    if isinstance(value, list):
        return [_with_units(x, parent) for x in value]
    if not isinstance(value, dict):
        return value
    if any(parent.endswith(suffix) for suffix in UNITS):
        return value
    out = {}
    for k, x in value.items():
        name = k
        if not isinstance(x, dict) and (k != "antsm" or parent == "comparisons"):
            name = UNIT_KEYS.get(k, k)
        out[name] = _with_units(x, k)
    return out


def claims_file(claims: dict, *, version: str, settings: dict, written_at: str) -> dict:
    """The document ``claims.json`` holds: the output of :func:`evaluate_claims` with the unit
    of every number in its key (:data:`UNITS`), the tdcontrol version, when it was written and
    the settings of the study.

    Args:
        claims: the output of :func:`evaluate_claims`.
        version: the tdcontrol version.
        settings: the study's settings (JSON-able).
        written_at: the time it is written, ISO 8601 in UTC.
    """
    return {"format": "tdcontrol.claims", "tdcontrol_version": version,
            "written_at_utc": written_at, "settings": settings,
            "units": {f"*{suffix}": unit for suffix, unit in UNITS.items()}
            | {"other numbers": "dimensionless (counts, shares, ratios, indices)"},
            **_with_units(claims)}
