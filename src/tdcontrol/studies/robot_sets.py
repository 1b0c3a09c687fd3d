"""The robot scenarios of a study (:mod:`tdcontrol.cases.scenarios`, MuJoCo arms): their
runs with every controller (:func:`run_robots`), their documents and how they are written
(:func:`write_scenario_set`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..controllers import registry
from . import documents
from ._set_writing import FIGURE_CONTROLLERS, Progress, _check_selection, _write_set

__all__ = ["ROBOT_CONTROLLERS", "PAYLOAD_ZOOM", "ScenarioSet", "require_robots", "run_robots",
           "scenario_document", "scenario_zoom_windows", "write_scenario_set"]

#: Controllers of the robot scenarios, in table order (those of
#: :data:`tdcontrol.cases.scenarios.CONTROLLERS`).
ROBOT_CONTROLLERS = registry.names(space="joint")
#: The zoom window around the payload time ``t_p`` of a robot scenario:
#: ``[t_p - PAYLOAD_ZOOM[0], t_p + PAYLOAD_ZOOM[1]]`` [s].
PAYLOAD_ZOOM = (0.25, 1.0)


@dataclass(frozen=True)
class ScenarioSet:
    """The runs of one robot scenario (:mod:`tdcontrol.cases.scenarios`) with every controller.

    Attributes:
        name: the scenario (``"panda-payload"``).
        results: controller name -> :class:`~tdcontrol.simulation.Result`.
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
        names: scenarios of :data:`tdcontrol.cases.scenarios.SCENARIOS` (default: all).
        controllers: names of :data:`ROBOT_CONTROLLERS`.
        duration: shortening override [s]: each scenario runs ``min(duration, its length)``.
        seed: seed of the measurement noise.
        progress: called as ``progress("robots", done, total, label)`` after each run.
        **overrides: handed to :func:`tdcontrol.cases.scenarios.scenario_study`.

    Returns:
        A tuple of :class:`ScenarioSet`, in the order of ``names``.

    Raises:
        ParameterError: an unknown scenario or controller, or a bad override.
        MissingDependency: MuJoCo or the robot descriptions are not installed.
    """
    from ..cases import scenarios

    names = tuple(scenarios.SCENARIOS if names is None else names)
    for name in names:
        scenarios.info(name)
    controllers, duration, seed = _check_selection(controllers, ROBOT_CONTROLLERS, duration,
                                                   seed)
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
    """The ``metrics.json`` document of a scenario set
    (:func:`tdcontrol.studies.documents.scenario_document`) with ``settings["shortened"]`` and
    ``settings["full_duration"]`` [s] added, and any ``settings`` given here."""
    from ..cases import scenarios

    extra = {"shortened": scenario_set.shortened, "full_duration": scenario_set.full_duration,
             **(settings or {})}
    return documents.scenario_document(scenario_set.results, scenario_set.name,
                                       roles=scenarios.ROLES, settings=extra)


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
        As :func:`write_run_set`.
    """
    from .. import plotting

    ss = scenario_set
    over_title = title or ss.title
    zoom_title = f"{title or ss.title}: tracking errors around the payload"
    if ss.shortened:
        over_title += f" [shortened to {ss.duration:g} s of {ss.full_duration:g} s]"
        zoom_title += f" [shortened to {ss.duration:g} s of {ss.full_duration:g} s]"
    tp = ss.payload_time
    events = {"payload picked up": tp} if tp is not None else None
    return _write_set(
        Path(directory), lambda: scenario_document(ss, settings=settings), ss.results,
        key=key or ss.name, formats=formats, figure_controllers=figure_controllers,
        titles=(over_title, zoom_title),
        draw_overview=lambda drawn, text: plotting.joint_overview_figure(
            drawn, title=text, torque_limit=ss.torque_limit, events=events),
        zoom_windows=scenario_zoom_windows(ss),
        draw_zoom=lambda drawn, wins, text: plotting.joint_zoom_figure(
            drawn, wins, title=text, events=events))
