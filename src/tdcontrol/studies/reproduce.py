"""The paper's comparative study: every case, every controller, both noise placements.

:func:`reproduce` runs the study and writes its artefacts; :func:`run_study` only simulates,
:func:`evaluate_claims` checks the paper's claims on the numbers of a study and
:func:`write_study` writes figures, metrics, results and the report.

>>> from tdcontrol import study
>>> s = study.reproduce("tdcontrol-results")           # 20 runs, figures and report
>>> verdict = s.claims["claims"][0]["verdicts"]["case1"]["verdict"]   # "holds", ...

Output layout (``DIR`` is the output directory)::

    DIR/report.md, DIR/report.html      the report (the HTML embeds its figures)
    DIR/claims.json                     the claims' verdicts and the numbers behind them
    DIR/metrics.csv                     every metric of every run, one row per value
    DIR/<set>/<set>-overview.png        nine panels, as the paper's Figures 2, 4, 6
    DIR/<set>/<set>-zoom.png            error windows, as the paper's Figures 3, 5, 7
    DIR/<set>/metrics.json, metrics.csv the metrics of the set's runs
    DIR/<set>/results/<controller>.npz  each run, readable by tdcontrol.Result.load

with ``<set>`` one of ``case1``, ``case2`` (noise variant A, the headline), ``case2-noiseB``
(variant B, the sensitivity run) and ``case3``. Noise variants only concern case 2.

Controllers: the paper's three (``antsm`` proposed, ``cntsm`` its Controller 2, ``ntsm`` its
Controller 3), classical ``tdc`` (not in the paper's figures; gains in :class:`~tdcontrol.TDC`)
and ``computed-torque`` (a model-based reference with an exact model, in the tables only).

Robots (``reproduce(..., robots=True)``, needs ``pip install 'tdcontrol[robots]'``): the
scenarios of :mod:`tdcontrol.scenarios` with every controller, written beside the cases::

    DIR/<scenario>/<scenario>-overview.png   one row per joint: error, torque, TDE error, K_hat
    DIR/<scenario>/<scenario>-zoom.png       errors before, around and after the payload
    DIR/<scenario>/metrics.json, metrics.csv :func:`tdcontrol.scenarios.scenario_metrics`
    DIR/<scenario>/results/<controller>.npz

with ``<scenario>`` ``panda-payload`` and ``ur5-tracking``; :func:`run_robots` simulates them,
:func:`write_scenario_set` writes one and :func:`scenario_winners` ranks the controllers in
each window.
"""

from __future__ import annotations

import csv
import dataclasses
import io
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
from ..errors import ParameterError
from ..metrics import summary
from ..simulation.closed_loop import Result

__all__ = [
    "STUDY_CONTROLLERS",
    "PAPER_CONTROLLERS",
    "FIGURE_CONTROLLERS",
    "ROLES",
    "WINDOW_NAMES",
    "THRESHOLDS",
    "RunSet",
    "Study",
    "plan",
    "run_study",
    "metrics_document",
    "metrics_rows",
    "evaluate_claims",
    "write_run_set",
    "write_study",
    "reproduce",
    "ROBOT_CONTROLLERS",
    "PAYLOAD_ZOOM",
    "ScenarioSet",
    "require_robots",
    "run_robots",
    "scenario_document",
    "scenario_zoom_windows",
    "scenario_winners",
    "write_scenario_set",
]

#: Controllers of the study, in table order.
STUDY_CONTROLLERS = ("antsm", "cntsm", "ntsm", "tdc", "computed-torque")
#: The three controllers the paper compares; its claims are about these.
PAPER_CONTROLLERS = ("antsm", "cntsm", "ntsm")
#: Controllers drawn in the figures: the TDC family (the model-based reference is left out).
FIGURE_CONTROLLERS = ("antsm", "cntsm", "ntsm", "tdc")
ROLES = {"antsm": "proposed (paper, eq. 39)", "cntsm": "paper's Controller 2 (eq. 37)",
         "ntsm": "paper's Controller 3 (eq. 38)", "tdc": "classical TDC (eq. 6), extra",
         "computed-torque": "model-based reference with an exact model, extra"}
#: Controllers of the robot scenarios, in table order (those of
#: :data:`tdcontrol.scenarios.CONTROLLERS`).
ROBOT_CONTROLLERS = ("antsm", "cntsm", "ntsm", "tdc", "computed-torque")
#: The zoom window around the payload time ``t_p`` of a robot scenario:
#: ``[t_p - PAYLOAD_ZOOM[0], t_p + PAYLOAD_ZOOM[1]]`` [s].
PAYLOAD_ZOOM = (0.25, 1.0)
#: Names of the three zoom windows of ``paper.WINDOWS``, in that order.
WINDOW_NAMES = ("initial phase", "peak phase", "steady phase")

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

Progress = Callable[[str, int, int, str], None]


@dataclass(frozen=True)
class RunSet:
    """The runs of one case (and noise variant) with every controller.

    Attributes:
        key: ``"case1"``, ``"case2"`` (variant A), ``"case2-noiseB"`` or ``"case3"`` (a
            custom run: its label).
        case: the paper case, 1, 2 or 3 (a custom run: its case or None).
        noise_variant: ``"A"`` or ``"B"`` for case 2, None otherwise.
        duration: simulated time [s] (shorter than the case's when shortened).
        windows: the zoom windows ``((t0, t1), ...)`` [s], clipped to ``duration``.
        results: controller name -> :class:`~tdcontrol.simulate.Result`.
        baseline_only: True for case-1 runs made only as the noise-free reference of claim 3
            (case 1 not requested); they are not written.
    """

    key: str
    case: int
    noise_variant: str | None
    duration: float
    windows: tuple
    results: dict
    baseline_only: bool = False

    @property
    def full_duration(self) -> float:
        """The case's own length [s] (a custom run: its duration)."""
        if self.case is None:
            return self.duration
        return paper.case_settings(self.case)["duration"]

    @property
    def shortened(self) -> bool:
        return self.duration < self.full_duration - 1e-9

    @property
    def title(self) -> str:
        """A one-line description for figure titles and headings."""
        if self.case is None:
            return self.key
        if self.case == 2:
            where = ("A: noise in the position error only" if self.noise_variant == "A"
                     else "B: noise through the finite differences")
            return f"Case 2, noise variant {where}"
        return {1: "Case 1 (smooth quintic reference)",
                3: "Case 3 (two-speed triangle wave, project assumption)"}[self.case]


@dataclass(frozen=True)
class Study:
    """A finished study: its run sets, the claims' evaluation and how long it took.

    Attributes:
        sets: the requested run sets, in the order case 1, 2 (A), 2 (B), 3.
        baseline: the noise-free case-1 runs used by claim 3 when case 1 was not requested.
        controllers: the controllers run.
        seed: noise seed.
        duration: the shortening override [s] or None.
        claims: the output of :func:`evaluate_claims`.
        wall_time: seconds spent simulating the paper's cases.
        robots: the robot scenarios' :class:`ScenarioSet` s (empty unless asked for).
    """

    sets: tuple
    baseline: RunSet | None
    controllers: tuple
    seed: int
    duration: float | None
    claims: dict = field(default_factory=dict)
    wall_time: float = 0.0
    robots: tuple = ()

    def set(self, key: str) -> RunSet:
        for s in self.sets:
            if s.key == key:
                return s
        raise KeyError(key)


def _set_key(case: int, variant: str | None) -> str:
    if case == 2 and variant == "B":
        return "case2-noiseB"
    return f"case{case}"


def plan(cases: Sequence[int] = paper.CASES,
         noise_variants: Sequence[str] = ("A", "B")) -> list[tuple[str, int, str | None]]:
    """The run sets of a study: ``[(key, case, noise_variant), ...]``.

    Args:
        cases: any of 1, 2, 3.
        noise_variants: ``"A"`` and/or ``"B"``; they apply to case 2 only.

    Raises:
        ParameterError: an unknown case or variant, or an empty selection.
    """
    own = "study"
    cases = sorted({v.check_int(own, "cases", c, lo=1, hi=3) for c in cases})
    variants = [v.check_choice(own, "noise_variants", nv, ("A", "B")) for nv in noise_variants]
    if not cases:
        raise ParameterError("study.cases must name at least one case, got none",
                             owner=own, name="cases")
    if not variants:
        raise ParameterError("study.noise_variants must name at least one of 'A', 'B', got "
                             "none", owner=own, name="noise_variants")
    out = []
    for case in cases:
        for nv in (sorted(set(variants)) if case == 2 else [None]):
            out.append((_set_key(case, nv), case, nv))
    return out


def _clip_windows(windows, duration: float) -> tuple:
    out = []
    for t0, t1 in windows:
        if t0 < duration - 1e-9:
            out.append((float(t0), float(min(t1, duration))))
    return tuple(out)


def run_study(cases: Sequence[int] = paper.CASES, noise_variants: Sequence[str] = ("A", "B"),
              controllers: Sequence[str] = STUDY_CONTROLLERS, *, duration: float | None = None,
              seed: int = 0, progress: Progress | None = None) -> Study:
    """Simulate the study (no files are written) and evaluate the claims.

    Args:
        cases, noise_variants: the selection, as for :func:`plan`.
        controllers: names of ``paper.CONTROLLERS``.
        duration: shortening override [s]: each case runs ``min(duration, its length)``.
        seed: seed of the measurement noise (case 2).
        progress: called as ``progress("simulate", done, total, label)`` after each run.

    Returns:
        A :class:`Study`.
    """
    own = "study"
    sets_plan = plan(cases, noise_variants)
    controllers = tuple(dict.fromkeys(
        v.check_choice(own, "controllers", c, paper.CONTROLLERS) for c in controllers))
    if not controllers:
        raise ParameterError("study.controllers must name at least one controller, got none",
                             owner=own, name="controllers")
    if duration is not None:
        duration = v.check_number(own, "duration", duration, lo=0.0, lo_open=True)
    seed = v.check_int(own, "seed", seed, lo=0)
    need_baseline = any(case == 2 for _, case, _ in sets_plan) and all(
        case != 1 for _, case, _ in sets_plan)
    todo = list(sets_plan) + ([("case1", 1, None)] if need_baseline else [])
    total = len(todo) * len(controllers)
    done = 0
    start = time.perf_counter()
    sets, baseline = [], None
    for i, (key, case, variant) in enumerate(todo):
        full = paper.case_settings(case)["duration"]
        dur = full if duration is None else min(duration, full)
        results = {}
        for name in controllers:
            overrides = {"duration": dur, "seed": seed}
            if variant is not None:
                overrides["noise_variant"] = variant
            results[name] = paper.run(case, name, **overrides)
            done += 1
            if progress is not None:
                progress("simulate", done, total, f"{key} {name}")
        rs = RunSet(key=key, case=case, noise_variant=variant, duration=dur,
                    windows=_clip_windows(paper.WINDOWS[case], dur), results=results,
                    baseline_only=i >= len(sets_plan))
        if rs.baseline_only:
            baseline = rs
        else:
            sets.append(rs)
    wall = time.perf_counter() - start
    st = Study(sets=tuple(sets), baseline=baseline, controllers=controllers, seed=seed,
               duration=duration, wall_time=wall)
    object.__setattr__(st, "claims", evaluate_claims(st))
    return st


# -- metrics ---------------------------------------------------------------------------------

def _record(result: Result, windows) -> dict:
    usable = [w for w in windows if result.t.size and w[0] < result.t[-1] - 1e-12]
    rec = {"status": result.status, "message": result.message}
    rec.update(summary(result, windows=usable))
    return rec


def metrics_document(run_set: RunSet, *, settings: Mapping | None = None) -> dict:
    """The ``metrics.json`` document of a run set.

    ``{"case": N, "label": key, "settings": {...}, "controllers": {name: record},
    "tdcontrol_version": ...}``; a record is :func:`tdcontrol.metrics.summary` (errors [rad],
    torques [N m], one value per joint, NaN as null) plus ``status``, ``message`` and
    ``role``. ``settings`` holds what the runs share (duration, dt, substeps, integrator,
    seed, noise, disturbance, plant, trajectory...), the zoom ``windows`` and each
    controller's parameters under ``controllers``; ``settings`` given here are added.
    """
    from .._version import __version__

    first = next(iter(run_set.results.values()))
    shared = {k: val for k, val in first.settings.items() if k != "controller"}
    shared.update(first.info.to_dict())
    shared["label"] = run_set.key
    shared["noise_variant"] = run_set.noise_variant
    shared["shortened"] = run_set.shortened
    shared["windows"] = {f"{t0:g}-{t1:g}": [t0, t1] for t0, t1 in run_set.windows}
    shared["controllers"] = {name: res.settings.get("controller", {})
                             for name, res in run_set.results.items()}
    if settings:
        shared.update(settings)
    records = {}
    for name, res in run_set.results.items():
        rec = _record(res, run_set.windows)
        rec["role"] = ROLES.get(name, "")
        records[name] = rec
    return {"case": run_set.case, "label": run_set.key, "settings": shared,
            "controllers": records, "tdcontrol_version": __version__}


_UNITS = {"rmse": "rad", "rmse_after_1s": "rad", "max_abs_error": "rad", "windows": "rad",
          "iae": "rad s", "ise": "rad^2 s", "itae": "rad s^2", "rms_torque": "N m",
          "tau_total_variation": "N m", "tde_error_rms": "N m", "K_hat_mean": "rad/s^2",
          "K_hat_max": "rad/s^2", "saturation_fraction": "1"}
CSV_COLUMNS = ("set", "case", "noise_variant", "controller", "metric", "window", "joint",
               "value", "unit")


def metrics_rows(document: Mapping) -> list[dict]:
    """The long-table rows of a ``metrics.json`` document: one per controller x metric
    (x window) x joint, with the columns of ``CSV_COLUMNS``; ``value`` is empty for NaN."""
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
                                 "unit": _UNITS.get(metric, "")})
    return rows


def _write_csv(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    _write_text(path, buf.getvalue())


def _write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (see :mod:`tdcontrol._atomic`)."""
    _atomic.write_text(path, text)


def _dump_json(obj) -> str:
    return json.dumps(obj, indent=2, allow_nan=False) + "\n"


# -- claims ----------------------------------------------------------------------------------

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


def _claim1(rs: RunSet) -> dict:
    res = {c: rs.results[c] for c in PAPER_CONTROLLERS if c in rs.results}
    if "antsm" not in res or len(res) < 2:
        return {"verdict": "not evaluated",
                "reason": "needs antsm and at least one of cntsm, ntsm"}
    thr = math.radians(THRESHOLDS["track_well_deg"])
    recs = {c: _record(r, rs.windows) for c, r in res.items()}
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
    for c in ("tdc", "computed-torque"):
        if c in rs.results:
            r = _record(rs.results[c], rs.windows)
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


def _claim2(rs: RunSet) -> dict:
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


def _claim3(rs: RunSet, clean: RunSet | None) -> dict:
    if clean is None:
        return {"verdict": "not evaluated", "reason": "needs the noise-free case-1 runs"}
    names = [c for c in PAPER_CONTROLLERS if c in rs.results and c in clean.results]
    if not names:
        return {"verdict": "not evaluated", "reason": "needs the paper's controllers"}
    extra = [c for c in ("tdc",) if c in rs.results and c in clean.results]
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


def evaluate_claims(study: Study) -> dict:
    """Judge the paper's three claims on the numbers of ``study``, per case and noise variant.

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
    claims = [
        {"id": 1, "text": "All three controllers track well and the proposed one (ANTSM) has "
                          "the smallest errors in all three cases.", "verdicts": {}},
        {"id": 2, "text": "K_hat rises when the errors grow (start-up, velocity reversals, "
                          "corners), falls back when they are small, and stays within "
                          "[K_min, K_max].", "verdicts": {}},
        {"id": 3, "text": "With measurement noise the torque is noisy but bounded, without "
                          "chattering.", "verdicts": {}},
    ]
    for rs in study.sets:
        claims[0]["verdicts"][rs.key] = _claim1(rs)
        claims[1]["verdicts"][rs.key] = _claim2(rs)
        if rs.case == 2:
            claims[2]["verdicts"][rs.key] = _claim3(rs, clean)
    return {"thresholds": dict(THRESHOLDS), "shortened": any(rs.shortened for rs in study.sets),
            "claims": claims}


# -- writing ---------------------------------------------------------------------------------

def _drawn(results: Mapping, figure_controllers) -> dict:
    """The runs the figures show: those named in ``figure_controllers`` (all when None, or
    when none of them is there)."""
    drawn = {c: r for c, r in results.items()
             if figure_controllers is None or c in figure_controllers}
    return drawn or dict(results)


def _diverged_note(drawn: Mapping) -> str:
    """Title suffix naming every drawn run that diverged, and when."""
    return "".join(f" [{name} diverged at t = {res.t[-1]:.4g} s]"
                   for name, res in drawn.items() if res.status != "ok")


def _write_numbers(out: Path, doc: dict, results: Mapping) -> dict:
    """``metrics.json``, ``metrics.csv`` and ``results/<controller>.npz`` of one set, in
    ``out``; returns the paths (figures are added by the caller)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {"metrics": out / "metrics.json", "csv": out / "metrics.csv", "results": {},
             "figures": {}, "png": {}}
    _write_text(paths["metrics"], _dump_json(doc))
    _write_csv(paths["csv"], metrics_rows(doc))
    for name, res in results.items():
        paths["results"][name] = res.save(out / "results" / f"{name}.npz")
    return paths


def write_run_set(run_set: RunSet, directory, *, formats: Sequence[str] = ("png",),
                  figure_controllers: Sequence[str] | None = FIGURE_CONTROLLERS,
                  settings: Mapping | None = None,
                  window_names: Sequence[str] | None = WINDOW_NAMES,
                  title: str | None = None) -> dict:
    """Write one run set: figures, ``metrics.json``, ``metrics.csv``, ``results/*.npz``.

    Args:
        run_set: the runs.
        directory: where to write (created).
        formats: figure formats (``png``, ``pdf``, ``svg``).
        figure_controllers: the controllers to draw (None: all).
        settings: extra entries of ``metrics.json``'s settings.
        window_names: panel names of the zoom windows (one per window), or None.
        title: figure title; default the run set's title with the paper's figure number.

    Returns:
        ``{"metrics": path, "csv": path, "results": {name: path}, "figures": {"overview":
        [paths], "zoom": [paths]}, "png": {"overview": bytes, "zoom": bytes}}``.
    """
    from .. import plotting

    out = Path(directory)
    doc = metrics_document(run_set, settings=settings)
    paths = _write_numbers(out, doc, run_set.results)
    drawn = _drawn(run_set.results, figure_controllers)
    figure_number = {1: (2, 3), 2: (4, 5), 3: (6, 7)}.get(run_set.case)
    over_title = title or run_set.title
    zoom_title = f"{title or run_set.title}: tracking errors in the zoom windows"
    if figure_number and title is None:
        over_title += f", as the paper's Figure {figure_number[0]}"
        # A line break keeps the long zoom title from wrapping mid-phrase on the narrower figure.
        zoom_title += f"\n(as the paper's Figure {figure_number[1]})"
    if run_set.shortened:
        over_title += f" [shortened to {run_set.duration:g} s]"
        zoom_title += f" [shortened to {run_set.duration:g} s]"
    over_title += _diverged_note(drawn)
    zoom_title += _diverged_note(drawn)
    fig = plotting.case_figure(drawn, case=run_set.case, title=over_title)
    paths["figures"]["overview"] = plotting.save_figure(
        fig, out / f"{run_set.key}-overview", formats)
    paths["png"]["overview"] = _png(fig, paths["figures"]["overview"], plotting)
    # A diverged run stops early: zoom only into windows that some drawn run reaches.
    wins = [w for w in run_set.windows
            if any(r.t.size and w[0] < r.t[-1] - 1e-12 for r in drawn.values())]
    if wins:
        names = window_names if window_names and len(window_names) == len(wins) else None
        fig = plotting.zoom_figure(drawn, wins, title=zoom_title, window_names=names)
        paths["figures"]["zoom"] = plotting.save_figure(fig, out / f"{run_set.key}-zoom",
                                                        formats)
        paths["png"]["zoom"] = _png(fig, paths["figures"]["zoom"], plotting)
    return paths


def _png(fig, written, plotting) -> bytes:
    for p in written:
        if p.suffix == ".png":
            return p.read_bytes()
    return plotting.png_bytes(fig)


# -- robot scenarios --------------------------------------------------------------------------

@dataclass(frozen=True)
class ScenarioSet:
    """The runs of one robot scenario (:mod:`tdcontrol.scenarios`) with every controller.

    Attributes:
        name: the scenario (``"panda-payload"``).
        results: controller name -> :class:`~tdcontrol.simulate.Result`.
        duration: simulated time [s].
        full_duration: the scenario's own length [s].
        wall_time: seconds spent simulating.
    """

    name: str
    results: dict
    duration: float
    full_duration: float
    wall_time: float = 0.0

    @property
    def shortened(self) -> bool:
        """Whether the runs are shorter than the scenario."""
        return self.duration < self.full_duration - 1e-9

    @property
    def scenario(self) -> dict:
        """``info.scenario`` of the runs (they share it)."""
        return next(iter(self.results.values())).info.scenario or {}

    @property
    def title(self) -> str:
        """The scenario's one-line description."""
        return self.scenario.get("title", self.name)

    @property
    def windows(self) -> dict:
        """The metric windows ``{label: (t0, t1)}`` [s] (none without a payload in the run)."""
        return {k: tuple(w) for k, w in self.scenario.get("windows", {}).items()}

    @property
    def payload_time(self) -> float | None:
        """When the payload is picked up [s], or None when the run has none or ends before."""
        sc = self.scenario
        if sc.get("payload_mass", 0.0) > 0.0 and sc.get("payload_time", math.inf) < self.duration:
            return float(sc["payload_time"])
        return None

    @property
    def torque_limit(self):
        """The per-joint torque limit [N m] (a list), or None."""
        return self.scenario.get("torque_limit")


def require_robots(names: Sequence[str] | None = None) -> None:
    """Check that the robot scenarios ``names`` (default: all) can run here.

    Raises:
        ParameterError: an unknown scenario.
        MissingDependency: MuJoCo or the robot descriptions are not installed (the message
            names ``pip install 'tdcontrol[robots]'``).
    """
    from ..cases import scenarios
    from ..plants import robots

    names = scenarios.SCENARIOS if names is None else names
    for robot in dict.fromkeys(scenarios.info(name).robot for name in names):
        robots.load(robot)


def run_robots(names: Sequence[str] | None = None,
               controllers: Sequence[str] = ROBOT_CONTROLLERS, *,
               duration: float | None = None, seed: int = 0,
               progress: Progress | None = None, **overrides) -> tuple:
    """Simulate robot scenarios with every controller (no files are written).

    Args:
        names: scenarios of :data:`tdcontrol.scenarios.SCENARIOS` (default: all).
        controllers: names of :data:`ROBOT_CONTROLLERS`.
        duration: shortening override [s]: each scenario runs ``min(duration, its length)``.
        seed: seed of the measurement noise.
        progress: called as ``progress("robots", done, total, label)`` after each run.
        **overrides: handed to :func:`tdcontrol.scenarios.scenario_study`.

    Returns:
        A tuple of :class:`ScenarioSet`, in the order of ``names``.

    Raises:
        ParameterError: an unknown scenario or controller, or a bad override.
        MissingDependency: MuJoCo or the robot descriptions are not installed.
    """
    from ..cases import scenarios

    own = "study"
    names = tuple(scenarios.SCENARIOS if names is None else names)
    for name in names:
        scenarios.info(name)
    if isinstance(controllers, str):
        controllers = (controllers,)
    controllers = tuple(dict.fromkeys(
        v.check_choice(own, "controllers", c, ROBOT_CONTROLLERS) for c in controllers))
    if not controllers:
        raise ParameterError("study.controllers must name at least one controller, got none",
                             owner=own, name="controllers")
    if duration is not None:
        duration = v.check_number(own, "duration", duration, lo=0.0, lo_open=True)
    seed = v.check_int(own, "seed", seed, lo=0)
    total = len(names) * len(controllers)
    out = []
    for i, name in enumerate(names):
        full = scenarios.info(name).duration
        dur = full if duration is None else min(duration, full)
        done = i * len(controllers)

        def step(_phase, k, _total, controller, done=done, name=name):
            if progress is not None:
                progress("robots", done + k, total, f"{name} {controller}")

        start = time.perf_counter()
        results = scenarios.scenario_study(name, controllers, progress=step, duration=dur,
                                           seed=seed, **overrides)
        out.append(ScenarioSet(name=name, results=results, duration=dur, full_duration=full,
                               wall_time=time.perf_counter() - start))
    return tuple(out)


def scenario_document(scenario_set: ScenarioSet, *, settings: Mapping | None = None) -> dict:
    """The ``metrics.json`` document of a scenario set:
    :func:`tdcontrol.scenarios.scenario_metrics` with ``settings["shortened"]`` and
    ``settings["full_duration"]`` [s] added, and any ``settings`` given here."""
    from ..cases import scenarios

    doc = scenarios.scenario_metrics(scenario_set.results, scenario_set.name)
    doc["settings"]["shortened"] = scenario_set.shortened
    doc["settings"]["full_duration"] = scenario_set.full_duration
    if settings:
        doc["settings"].update(settings)
    return doc


def scenario_zoom_windows(scenario_set: ScenarioSet) -> dict:
    """The windows of the zoom figure ``{label: (t0, t1)}`` [s]: ``"before payload"``, the
    payload pick-up (``PAYLOAD_ZOOM`` around it) and ``"after payload"``; none without a
    payload in the run."""
    tp = scenario_set.payload_time
    if tp is None:
        return {}
    wins = scenario_set.windows
    out = {}
    if "before payload" in wins:
        out["before payload"] = wins["before payload"]
    lo = max(0.0, tp - PAYLOAD_ZOOM[0])
    hi = min(scenario_set.duration, tp + PAYLOAD_ZOOM[1])
    if hi > lo:
        out["at the payload"] = (lo, hi)
    if "after payload" in wins:
        out["after payload"] = wins["after payload"]
    return out


def _rms(values) -> float | None:
    """RMS over the joints of per-joint RMSEs (the RMSE of every joint's error together)."""
    if values is None or not len(values) or any(x is None for x in values):
        return None
    return math.sqrt(sum(x * x for x in values) / len(values))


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
    windows = document["settings"].get("windows", {})
    columns = [("whole run", "rmse", None), ("t >= 1 s", "rmse_after_1s", None)]
    columns += [(w, w, list(span)) for w, span in windows.items()]
    out = []
    for label, key, span in columns:
        values = {c: (rec.get("windows", {}).get(key) if span is not None else rec.get(key))
                  for c, rec in recs.items()}
        overall = {c: _rms(vals) for c, vals in values.items()}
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


def write_scenario_set(scenario_set: ScenarioSet, directory, *,
                       formats: Sequence[str] = ("png",),
                       figure_controllers: Sequence[str] | None = FIGURE_CONTROLLERS,
                       settings: Mapping | None = None, key: str | None = None,
                       title: str | None = None) -> dict:
    """Write one scenario set: figures, ``metrics.json``, ``metrics.csv``, ``results/*.npz``.

    Args:
        scenario_set: the runs.
        directory: where to write (created).
        formats: figure formats (``png``, ``pdf``, ``svg``).
        figure_controllers: the controllers to draw (None, or none of them run: all).
        settings: extra entries of ``metrics.json``'s settings.
        key: file name prefix of the figures (default: the scenario's name).
        title: figure title (default: the scenario's title).

    Returns:
        As :func:`write_run_set`: ``{"metrics", "csv", "results": {name: path}, "figures":
        {"overview": [paths], "zoom": [paths]}, "png": {kind: bytes}, "document": dict}``.
    """
    from .. import plotting

    ss = scenario_set
    out = Path(directory)
    doc = scenario_document(ss, settings=settings)
    paths = _write_numbers(out, doc, ss.results)
    paths["document"] = doc
    drawn = _drawn(ss.results, figure_controllers)
    key = key or ss.name
    over_title = title or ss.title
    zoom_title = f"{title or ss.title}: tracking errors around the payload"
    if ss.shortened:
        over_title += f" [shortened to {ss.duration:g} s of {ss.full_duration:g} s]"
        zoom_title += f" [shortened to {ss.duration:g} s of {ss.full_duration:g} s]"
    over_title += _diverged_note(drawn)
    zoom_title += _diverged_note(drawn)
    tp = ss.payload_time
    events = {"payload picked up": tp} if tp is not None else None
    fig = plotting.joint_overview_figure(drawn, title=over_title, torque_limit=ss.torque_limit,
                                         events=events)
    paths["figures"]["overview"] = plotting.save_figure(fig, out / f"{key}-overview", formats)
    paths["png"]["overview"] = _png(fig, paths["figures"]["overview"], plotting)
    # A diverged run stops early: zoom only into windows that some drawn run reaches.
    wins = {label: w for label, w in scenario_zoom_windows(ss).items()
            if any(r.t.size and w[0] < r.t[-1] - 1e-12 for r in drawn.values())}
    if wins:
        fig = plotting.joint_zoom_figure(drawn, wins, title=zoom_title, events=events)
        paths["figures"]["zoom"] = plotting.save_figure(fig, out / f"{key}-zoom", formats)
        paths["png"]["zoom"] = _png(fig, paths["figures"]["zoom"], plotting)
    return paths


def write_study(study: Study, out, *, formats: Sequence[str] = ("png",),
                progress: Progress | None = None) -> dict:
    """Write every artefact of ``study`` under ``out`` (layout in the module docstring).

    Returns:
        ``{"sets": {key: paths of write_run_set}, "robots": {scenario: paths of
        write_scenario_set}, "claims": path, "metrics_csv": path, "report_md": path,
        "report_html": path}``.
    """
    from . import report

    formats = tuple(dict.fromkeys(formats))
    if not formats:
        raise ParameterError("study.formats must name at least one figure format, got none",
                             owner="study", name="formats")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = {"sets": {}, "robots": {}}
    rows = []
    keys = [rs.key for rs in study.sets] + [ss.name for ss in study.robots]
    total = len(keys)
    for i, item in enumerate((*study.sets, *study.robots)):
        if progress is not None:
            progress("write", i, total, keys[i])
        if isinstance(item, ScenarioSet):
            paths = written["robots"][item.name] = write_scenario_set(
                item, out / item.name, formats=formats)
        else:
            paths = written["sets"][item.key] = write_run_set(item, out / item.key,
                                                              formats=formats)
        rows += metrics_rows(json.loads(paths["metrics"].read_text(encoding="utf-8")))
        if progress is not None:
            progress("write", i + 1, total, keys[i])
    written["metrics_csv"] = out / "metrics.csv"
    _write_csv(written["metrics_csv"], rows)
    written["claims"] = out / "claims.json"
    _write_text(written["claims"], _dump_json(study.claims))
    md, html = report.render(study, written, out)
    written["report_md"] = out / "report.md"
    written["report_html"] = out / "report.html"
    _write_text(written["report_md"], md)
    _write_text(written["report_html"], html)
    return written


def reproduce(out="tdcontrol-results", *, cases: Sequence[int] = paper.CASES,
              noise_variants: Sequence[str] = ("A", "B"), formats: Sequence[str] = ("png",),
              controllers: Sequence[str] = STUDY_CONTROLLERS, duration: float | None = None,
              seed: int = 0, robots: bool = False, progress: Progress | None = None) -> Study:
    """Run the paper's study and write all its artefacts under ``out``.

    Args:
        out: output directory (created).
        cases, noise_variants, controllers, duration, seed: as for :func:`run_study`;
            ``controllers``, ``duration`` and ``seed`` apply to the robot scenarios too.
        formats: figure formats.
        robots: also run the robot scenarios (:func:`run_robots`) and write them beside the
            cases, with a section of the report. Checked before anything runs.
        progress: ``progress(phase, done, total, label)`` with phase ``"simulate"`` (one step
            per run of the paper's cases), ``"robots"`` (one per robot run), then ``"write"``
            (called before and after each set is written).

    Returns:
        The :class:`Study`; its artefacts are on disk.

    Raises:
        MissingDependency: ``robots`` without MuJoCo or the robot descriptions installed.
    """
    from .. import plotting

    for f in formats:
        v.check_choice("study", "formats", f, plotting.FORMATS)
    if robots:
        # Fail before the paper's cases run, not after.
        require_robots()
        for c in controllers:
            v.check_choice("study", "controllers", c, ROBOT_CONTROLLERS)
    st = run_study(cases, noise_variants, controllers, duration=duration, seed=seed,
                   progress=progress)
    if robots:
        sets = run_robots(None, controllers, duration=duration, seed=seed, progress=progress)
        st = dataclasses.replace(st, robots=sets)
    write_study(st, out, formats=formats, progress=progress)
    return st
