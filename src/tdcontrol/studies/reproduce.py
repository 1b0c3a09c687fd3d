"""The paper's comparative study: every case, every controller, both noise placements.

:func:`reproduce` runs the study and writes its artefacts; :func:`run_study` only simulates,
:func:`evaluate_claims` checks the paper's claims on the numbers of a study and
:func:`write_study` writes figures, metrics, results and the report.

>>> from tdcontrol.studies import reproduce as study
>>> s = study.reproduce("tdcontrol-reproduce")           # 20 runs, figures and report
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
scenarios of :mod:`tdcontrol.cases.scenarios` with every controller, written beside the cases::

    DIR/<scenario>/<scenario>-overview.png   one row per joint: error, torque, TDE error, K_hat
    DIR/<scenario>/<scenario>-zoom.png       errors before, around and after the payload
    DIR/<scenario>/metrics.json, metrics.csv :func:`~tdcontrol.studies.documents.scenario_document`
    DIR/<scenario>/results/<controller>.npz

with ``<scenario>`` ``panda-payload`` and ``ur5-tracking``; :func:`run_robots` simulates them,
:func:`write_scenario_set` writes one and :func:`scenario_winners` ranks the controllers in
each window.

Robustness (``reproduce(..., robustness=True)``): the two-link robustness study of
:mod:`tdcontrol.studies.robustness` (every law against a ladder of each plant effect), written
beside the cases with a section of the report::

    DIR/robustness/robustness.csv, .md, .json, .png
"""

from __future__ import annotations

import dataclasses
import datetime
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .. import _atomic
from .. import _validate as v
from .._version import __version__
from ..cases import paper
from ..controllers import registry
from ..errors import ParameterError
from . import documents
from ._set_writing import (  # noqa: F401 - FIGURE_CONTROLLERS: public here
    FIGURE_CONTROLLERS,
    Progress,
    _check_selection,
    _write_set,
)
from .claims import PAPER_CONTROLLERS, THRESHOLDS, claims_file, evaluate_claims
from .ranking import scenario_winners
from .report_document import report_document, report_entry
from .robot_sets import (
    PAYLOAD_ZOOM,
    ROBOT_CONTROLLERS,
    ScenarioSet,
    require_robots,
    run_robots,
    scenario_document,
    scenario_zoom_windows,
    write_scenario_set,
)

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
    "report_entry",
    "report_document",
]

#: Controllers of the study, in table order.
STUDY_CONTROLLERS = registry.names(space="joint")
ROLES = paper.ROLES
#: Names of the three zoom windows of ``paper.WINDOWS``, in that order.
WINDOW_NAMES = ("initial phase", "peak phase", "steady phase")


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
        results: controller name -> :class:`~tdcontrol.simulation.Result`.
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
        task_robots: the task-space scenarios' sets
            (:class:`~tdcontrol.studies.task_space.TaskScenarioSet`, with ``robots``).
        timings: where the time of :func:`reproduce` went [s]: ``"simulate"`` (the paper's
            cases), ``"robots"`` (the robot and task-space scenarios, with ``robots``),
            ``"robustness"`` (with ``robustness``), the phases of :func:`write_study`
            (``"sets"``, ``"figures"``, ``"files"``, ``"claims"``, ``"report"``, ...; see its
            ``timings``) and ``"total"``; empty for a study that was not written by
            :func:`reproduce`.
        robustness: the two-link
            :class:`~tdcontrol.studies.robustness.RobustnessStudy`, or None (not asked for).
    """

    sets: tuple
    baseline: RunSet | None
    controllers: tuple
    seed: int
    duration: float | None
    claims: dict = field(default_factory=dict)
    wall_time: float = 0.0
    robots: tuple = ()
    task_robots: tuple = ()
    timings: dict = field(default_factory=dict)
    robustness: object = None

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
    sets_plan = plan(cases, noise_variants)
    controllers, duration, seed = _check_selection(controllers, paper.CONTROLLERS, duration,
                                                   seed)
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


# -- documents -------------------------------------------------------------------------------

def metrics_document(run_set: RunSet, *, settings: Mapping | None = None) -> dict:
    """The ``metrics.json`` document of a run set
    (:func:`tdcontrol.studies.documents.set_document`):
    ``{"case", "label", "settings", "controllers": {name: record}, "tdcontrol_version"}``; a
    record is :func:`tdcontrol.metrics.summary` (errors [rad], torques [N m], one value per
    joint, NaN as null) plus ``status``, ``message`` and ``role``. ``settings`` holds what the
    runs share, the zoom ``windows``, each controller's parameters under ``controllers``, the
    noise variant and whether the runs were shortened; ``settings`` given here are added.
    """
    extra = {"noise_variant": run_set.noise_variant, "shortened": run_set.shortened,
             **(settings or {})}
    return documents.set_document(run_set.results, label=run_set.key, windows=run_set.windows,
                                  roles=ROLES, settings=extra)


metrics_rows = documents.metrics_rows


# -- writing ---------------------------------------------------------------------------------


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
        [paths], "zoom": [paths]}, "png": {"overview": bytes, "zoom": bytes},
        "document": dict, "timings": {"files": s, "figures": s}}`` (seconds spent on the
        metrics and results files and on the figures).
    """
    from .. import plotting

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

    def zoom(drawn, wins, text):
        names = window_names if window_names and len(window_names) == len(wins) else None
        if names is not None and tuple(names) == WINDOW_NAMES and run_set.case == 3:
            # Case 3's last window (12-15 s) holds the reference's corner at 13 s: named for
            # it (the figure title only; metrics.json and metrics.csv key windows "t0-t1").
            t0, t1 = wins[2]
            names = (*names[:2], "corner at 13 s" if t0 < 13.0 < t1 else "late phase")
        return plotting.zoom_figure(drawn, wins, title=text, window_names=names)

    return _write_set(
        Path(directory), lambda: metrics_document(run_set, settings=settings),
        run_set.results,
        key=run_set.key, formats=formats, figure_controllers=figure_controllers,
        titles=(over_title, zoom_title),
        draw_overview=lambda drawn, text: plotting.case_figure(drawn, case=run_set.case,
                                                               title=text),
        zoom_windows=run_set.windows, draw_zoom=zoom)


def _write_item(item, out: Path, formats) -> dict:
    """Write one set of a study (a paper case, a robot or a task-space scenario) under
    ``out``; the paths returned carry ``timings`` (seconds per phase)."""
    if isinstance(item, RunSet):
        return write_run_set(item, out / item.key, formats=formats)
    if isinstance(item, ScenarioSet):
        return write_scenario_set(item, out / item.name, formats=formats)
    from .task_space import write_task_scenario_set

    start = time.perf_counter()
    paths = write_task_scenario_set(item, out / item.name, formats=formats)
    paths["timings"] = {"task_space": time.perf_counter() - start}
    return paths


def write_study(study: Study, out, *, formats: Sequence[str] = ("png",),
                progress: Progress | None = None, workers: int | None = None) -> dict:
    """Write every artefact of ``study`` under ``out`` (layout in the module docstring).

    The sets are written side by side in forked worker processes, one per available CPU
    (``workers`` caps them; 1 writes serially), where forking is safe
    (:func:`tdcontrol.studies._forked.fork_unsafe_reason`: Linux and the BSDs, no other
    Python thread running, no numba thread pool that is not fork-safe); serially otherwise.
    The files are the same either way.

    Returns:
        ``{"sets": {key: paths of write_run_set}, "robots": {scenario: paths of
        write_scenario_set}, "task_robots": {scenario: paths of write_task_scenario_set}
        (with task-space scenarios), "robustness": paths of
        :meth:`~tdcontrol.studies.robustness.RobustnessStudy.write` (with a robustness study),
        "claims": path, "metrics_csv": path, "report_md": path, "report_html": path,
        "timings": {...}}``; ``timings`` holds the seconds spent writing
        the sets (``"sets"``, wall time), within them on ``"figures"`` and ``"files"``
        (metrics and results; both summed over the sets, so more than ``"sets"`` when the
        sets are written in parallel), on the task-space sets (``"task_space"``), on the
        study's own ``"claims"`` and ``metrics.csv`` and on the ``"report"``, and the
        number of ``"processes"`` that wrote the sets.
    """
    from . import report
    from ._forked import run_tasks

    formats = tuple(dict.fromkeys(formats))
    if not formats:
        raise ParameterError("study.formats must name at least one figure format, got none",
                             owner="study", name="formats")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    items = (*study.sets, *study.robots, *study.task_robots)
    keys = [getattr(item, "key", None) or item.name for item in items]
    total = len(items)
    finished = []

    def written_one(i):
        finished.append(i)
        if progress is not None:
            progress("write", len(finished), total, keys[i])

    if progress is not None and total:
        progress("write", 0, total, keys[0])
    start = time.perf_counter()
    parts, processes = run_tasks(lambda i: _write_item(items[i], out, formats), total,
                                 workers=workers, on_done=written_one)
    timings = {"sets": time.perf_counter() - start, "figures": 0.0, "files": 0.0}
    for paths in parts:
        for phase, seconds in paths.pop("timings").items():
            timings[phase] = timings.get(phase, 0.0) + seconds
    timings["processes"] = processes
    written = {"sets": {}, "robots": {}}
    if study.task_robots:
        written["task_robots"] = {}
    rows = []
    for item, paths in zip(items, parts, strict=True):
        if isinstance(item, RunSet):
            written["sets"][item.key] = paths
        elif isinstance(item, ScenarioSet):
            written["robots"][item.name] = paths
        else:
            written["task_robots"][item.name] = paths
            continue
        rows += documents.metrics_rows(paths["document"])
    start = time.perf_counter()
    written["metrics_csv"] = out / "metrics.csv"
    documents.write_csv(written["metrics_csv"], rows)
    written["claims"] = out / "claims.json"
    first = next(iter(study.sets[0].results.values())) if study.sets else None
    settings = {"cases": [rs.case for rs in study.sets], "sets": [rs.key for rs in study.sets],
                "controllers": list(study.controllers), "seed": study.seed,
                "duration_s": study.duration,
                "dt_s": first.settings.get("dt") if first is not None else None,
                "substeps": first.settings.get("substeps") if first is not None else None}
    stamp = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    _atomic.write_text(written["claims"], documents.dump_json(claims_file(
        study.claims, version=__version__, settings=settings, written_at=stamp)))
    timings["claims"] = time.perf_counter() - start
    if study.robustness is not None:
        start = time.perf_counter()
        written["robustness"] = study.robustness.write(out / "robustness", formats=formats)
        timings["robustness_files"] = time.perf_counter() - start
    start = time.perf_counter()
    document = report_document(study, written, out)
    if study.robustness is not None:
        paths = written["robustness"]
        shown = next((p for p in paths["figures"] if p.suffix == ".png"), paths["figures"][0])
        document["robustness"] = {"document": study.robustness.to_dict(),
                                  "figure": {"path": shown.relative_to(out).as_posix(),
                                             "png": paths["png"]}}
    md, html = report.render(document, out)
    written["report_md"] = out / "report.md"
    written["report_html"] = out / "report.html"
    _atomic.write_text(written["report_md"], md)
    _atomic.write_text(written["report_html"], html)
    timings["report"] = time.perf_counter() - start
    written["timings"] = timings
    return written


def reproduce(out="tdcontrol-reproduce", *, cases: Sequence[int] = paper.CASES,
              noise_variants: Sequence[str] = ("A", "B"), formats: Sequence[str] = ("png",),
              controllers: Sequence[str] = STUDY_CONTROLLERS, duration: float | None = None,
              seed: int = 0, robots: bool = False, robustness: bool = False,
              progress: Progress | None = None, workers: int | None = None) -> Study:
    """Run the paper's study and write all its artefacts under ``out``.

    Args:
        out: output directory (created).
        cases, noise_variants, controllers, duration, seed: as for :func:`run_study`;
            ``controllers``, ``duration`` and ``seed`` apply to the robot scenarios too.
        formats: figure formats.
        robots: also run the robot scenarios (:func:`run_robots`) and write them beside the
            cases, with a section of the report, and the task-space scenarios
            (``panda-circle``: :func:`tdcontrol.studies.task_space.write_task_scenario_set`)
            with a section of their own. Checked before anything runs.
        robustness: also run the robustness study on the two-link arm
            (:func:`tdcontrol.studies.robustness.robustness`: every law of the registry, each
            run as long as ``duration`` if that is shorter than the study's default) and write
            it in ``out/robustness/`` with a section of the report.
        progress: ``progress(phase, done, total, label)`` with phase ``"simulate"`` (one step
            per run of the paper's cases), ``"robots"`` (one per robot run), ``"robustness"``
            (one per run of the robustness study), then ``"write"``
            (``done`` sets written of ``total``: once with 0, then as each set is done).
        workers: at most this many processes write the sets (None: one per available CPU;
            1: serially), as for :func:`write_study`.

    Returns:
        The :class:`Study` with its ``timings``; its artefacts are on disk.

    Raises:
        MissingDependency: ``robots`` without MuJoCo or the robot descriptions installed.
    """
    from .. import plotting

    begin = time.perf_counter()
    for f in formats:
        v.check_choice("study", "formats", f, plotting.FORMATS)
    if workers is not None:
        workers = v.check_int("study", "workers", workers, lo=1)
    if robots:
        # Fail before the paper's cases run, not after.
        require_robots()
        for c in controllers:
            v.check_choice("study", "controllers", c, ROBOT_CONTROLLERS)
    st = run_study(cases, noise_variants, controllers, duration=duration, seed=seed,
                   progress=progress)
    timings = {"simulate": st.wall_time}
    if robots:
        from ..cases import scenarios
        from .task_space import run_task_scenarios

        start = time.perf_counter()
        sets = run_robots(None, controllers, duration=duration, seed=seed, progress=progress)
        # The task-space scenarios run the same laws in task space, and ANTSM in joint space
        # through inverse kinematics alongside ANTSM.
        wanted = set(controllers) | ({"antsm-joint"} if "antsm" in controllers else set())
        task_sets = tuple(
            run_task_scenarios([name], [c for c in spec.controllers if c in wanted],
                               duration=duration, seed=seed, progress=progress)[0]
            for name, spec in scenarios.TASK_SCENARIOS.items())
        st = dataclasses.replace(st, robots=sets, task_robots=task_sets)
        timings["robots"] = time.perf_counter() - start
    if robustness:
        from . import robustness as rob

        start = time.perf_counter()
        rob_duration = None if duration is None else min(duration, rob.DEFAULT_DURATION)
        forward = None if progress is None else (
            lambda phase, done, total, label: progress("robustness", done, total, label))
        # Run by run, not in a parallel batch: numba's thread pool is not fork-safe, and the
        # sets are written by forked workers next.
        st = dataclasses.replace(st, robustness=rob.robustness(
            duration=rob_duration, seed=seed, batch=False, progress=forward))
        timings["robustness"] = time.perf_counter() - start
    written = write_study(st, out, formats=formats, progress=progress, workers=workers)
    timings.update(written["timings"])
    timings["total"] = time.perf_counter() - begin
    return dataclasses.replace(st, timings=timings)
