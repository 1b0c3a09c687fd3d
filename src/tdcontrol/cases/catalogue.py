"""One catalogue of every case: the paper's (``case1``, ``case2``, ``case2-noiseB``,
``case3``), the paper's arm in Cartesian space (``case1-cartesian``) and the robot scenarios
(``panda-payload``, ``ur5-tracking``, ``iiwa-tracking``, ``panda-circle`` in task space), each
by name, with tags.

>>> from tdcontrol import cases
>>> case = cases.load("case2-noiseB", "antsm", duration=0.5)
>>> case.settings.noise_variant, case.settings.duration, case.tags[:2]
('B', 0.5, ('paper', 'study'))
>>> case.settings["noise_variant"]          # the settings are also a read-only mapping
'B'
>>> result = case.run()                     # paper.run(2, "antsm", noise_variant="B", duration=0.5)
>>> case.replace(duration=0.2).overrides    # what the case's run is given
mappingproxy({'noise_variant': 'B', 'duration': 0.2})
>>> cases.available(tag="task-space")
('case1-cartesian', 'panda-circle')

:func:`load` checks the names at once (the case, the controller, the overrides; the values are
checked by the run) and returns a frozen :class:`Case`; :meth:`Case.run` calls the case's own
function with the same arguments, :func:`tdcontrol.cases.paper.run`,
:func:`tdcontrol.cases.scenarios.run_scenario` or
:func:`tdcontrol.cases.task_space.run_cartesian`, so its result is theirs bit for bit.
:attr:`Case.settings` is the case's typed, frozen run settings after the overrides
(:class:`~tdcontrol.cases.settings.PaperSettings` for the paper's arm,
:class:`~tdcontrol.cases.settings.ScenarioSettings` for the robots; made when first read, which
for a robot loads its description), :attr:`Case.overrides` what its run is given.

Names are listed in a fixed order: the paper's cases, ``case1-cartesian``, then the robot
scenarios in the order of :func:`tdcontrol.cases.scenarios.available`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from .. import _validate as v
from ..simulation import Result
from . import paper, scenarios, task_space
from .settings import PaperSettings, ScenarioSettings

__all__ = ["Case", "load", "available", "TAGS", "controllers", "joints", "override_names",
           "paper_case"]


@dataclass(frozen=True)
class _Entry:
    name: str
    title: str
    tags: tuple[str, ...]
    controllers: tuple[str, ...]
    fixed: Mapping[str, Any]
    # check(owner, controller, overrides) raises on a name the run would refuse.
    check: Callable[[str, str, Mapping], None]
    # run(controller, **overrides) -> Result
    run: Callable[..., Result]
    # settings(overrides) -> the typed run settings
    settings: Callable[[Mapping], PaperSettings | ScenarioSettings]
    joints: int
    # overrides() -> every override name the case takes (with some controller)
    overrides: Callable[[], tuple[str, ...]] = tuple
    paper_case: int | None = None
    # accepts() -> every controller load() takes: ``controllers`` (the study's, in table order)
    # and those the case's function also runs by name (the comparison baselines; on the
    # paper's cases the user's registered laws too); None: ``controllers``.
    accepts: Callable[[], tuple[str, ...]] | None = None


@dataclass(frozen=True)
class Case:
    """One case of the catalogue with one controller, as :func:`load` made it; nothing is
    simulated until :meth:`run`.

    Attributes:
        name: the catalogue name (``"case2-noiseB"``, ``"panda-payload"``).
        controller: the controller's name (one of :attr:`controllers`).
        tags: the case's tags (:data:`TAGS`), e.g. ``("paper", "study", "joint-space", ...)``.
        title: a one-line description.
        controllers: every controller the case runs, in table order.
        overrides: read-only: the keyword arguments its run gets, the case's own (case 2's
            ``noise_variant``) and the overrides given to :func:`load` (gains included).
        joints: the number of joints of its arm (of the per-joint metrics).
        paper_case: the paper's case number (1, 2 or 3) of the paper's entries, else None.

    :attr:`settings` is the typed form of the run settings after :attr:`overrides`.
    """

    name: str
    controller: str
    tags: tuple[str, ...]
    title: str
    controllers: tuple[str, ...]
    overrides: Mapping[str, Any]
    joints: int
    paper_case: int | None = None

    @functools.cached_property
    def settings(self) -> PaperSettings | ScenarioSettings:
        """The case's run settings after :attr:`overrides`, frozen and typed
        (:class:`~tdcontrol.cases.settings.PaperSettings` for the paper's arm and its Cartesian
        case, :class:`~tdcontrol.cases.settings.ScenarioSettings` for the robot scenarios;
        ``panda-circle``'s are those of its base scenario ``panda-payload`` with its payload).
        Also a read-only mapping: ``case.settings["noise_variant"]``.

        Raises:
            ParameterError: a value out of range (for a robot, the checks of
                :func:`tdcontrol.cases.scenarios.scenario_settings`).
            MissingDependency: for a robot, MuJoCo or its description is not installed.
        """
        return _ENTRIES[self.name].settings(self.overrides)

    def replace(self, **overrides) -> Case:
        """The same case with ``overrides`` added to :attr:`overrides`, checked as by
        :func:`load`.

        Raises:
            ParameterError: as :func:`load`.
        """
        return load(self.name, self.controller, **{**self.overrides, **overrides})

    def run(self, **overrides) -> Result:
        """Simulate the case: the case's function with :attr:`overrides` and then
        ``overrides`` (``progress=`` too, for the robot scenarios).

        Raises:
            ParameterError: an override the run refuses, or one that changes a setting the
                case fixes (``noise_variant`` of ``case2-noiseB``).
        """
        entry = _ENTRIES[self.name]
        _check_fixed(f"cases.load({self.name!r}).run", entry, overrides)
        return entry.run(self.controller, **{**self.overrides, **overrides})


def _check_fixed(owner: str, entry: _Entry, overrides: Mapping) -> None:
    for key, fixed in entry.fixed.items():
        if key in overrides and overrides[key] != fixed:
            v.reject(owner, key, f"be {fixed!r}: case {entry.name!r} fixes it", overrides[key])


# ----------------------------------------------------------------------------------------------
# the entries


def _paper_entry(name: str, case: int, title: str, tags: tuple, fixed: dict) -> _Entry:
    def check(owner, controller, overrides):
        paper.build_run(case, controller, owner=owner, **overrides)

    def run(controller, **overrides):
        return paper.run(case, controller, **overrides)

    return _Entry(name=name, title=title, tags=("paper", "study", "joint-space", "two-link", *tags),
                  controllers=paper.CONTROLLERS, fixed=MappingProxyType(fixed), check=check,
                  run=run, settings=lambda overrides: paper.case_settings(case, **overrides),
                  joints=paper.arm().n, overrides=paper.override_names, paper_case=case,
                  accepts=paper.controller_names)


def _scenario_entry(name: str) -> _Entry:
    spec = scenarios.info(name)
    task = isinstance(spec, scenarios.TaskScenarioSpec)
    study = name in scenarios.SCENARIOS or name in scenarios.TASK_SCENARIOS
    tags = ("robot", "mujoco", *(("study",) if study else ()),
            "task-space" if task else "joint-space", spec.robot, spec.kind)
    payload = (task_space.PANDA_CIRCLE["payload_mass"] if name == task_space.PANDA_CIRCLE["name"]
               else getattr(spec, "payload_mass", 0.0))
    if payload > 0.0:
        tags += ("payload",)
    if getattr(spec, "noise_sigma", 0.0) > 0.0:
        tags += ("noise",)

    def check(owner, controller, overrides):
        scenarios.check_overrides(name, controller, overrides, owner=owner)

    def run(controller, **overrides):
        return scenarios.run_scenario(name, controller, **overrides)

    def settings(overrides):
        if task:
            return task_space.panda_circle_settings(**overrides)
        return scenarios.scenario_settings(name, **overrides)

    joints = len(scenarios.info(task_space.BASE_SCENARIO if task else name).points[0])
    return _Entry(name=name, title=spec.title, tags=tuple(dict.fromkeys(tags)),
                  controllers=spec.controllers if task else scenarios.CONTROLLERS,
                  fixed=MappingProxyType({}), check=check, run=run, settings=settings,
                  joints=joints,
                  overrides=lambda: tuple(spec.overrides if task else scenarios.OVERRIDES),
                  accepts=None if task else lambda: scenarios.RUNNABLE)


def _cartesian_entry(case: int) -> _Entry:
    def check(owner, controller, overrides):
        allowed = task_space.cartesian_overrides(controller, owner=owner)
        v.check_no_unknown(owner, overrides, allowed, what="override")

    def run(controller, **overrides):
        return task_space.run_cartesian(case, controller, **overrides)

    return _Entry(name=f"case{case}-cartesian",
                  title=f"the paper's arm, case {case} in Cartesian space (task-space laws)",
                  tags=("task-space", "two-link"), controllers=task_space.CARTESIAN_CONTROLLERS,
                  fixed=MappingProxyType({}), check=check, run=run,
                  settings=lambda overrides: paper.case_settings(case, **overrides),
                  joints=paper.arm().n,
                  overrides=lambda: tuple(sorted(set().union(*(
                      task_space.cartesian_overrides(c)
                      for c in task_space.CARTESIAN_CONTROLLERS)))))


def _entries() -> dict[str, _Entry]:
    out = [
        _paper_entry("case1", 1, "paper case 1: quintic via points, no noise", (), {}),
        _paper_entry("case2", 2, "paper case 2: case 1 with measurement noise, variant A",
                     ("noise",), {"noise_variant": "A"}),
        _paper_entry("case2-noiseB", 2, "paper case 2 with noise variant B (through the "
                     "backward differences too)", ("noise",), {"noise_variant": "B"}),
        _paper_entry("case3", 3, "paper case 3: two-speed triangle wave", (), {}),
        _cartesian_entry(1),
        *(_scenario_entry(name) for name in scenarios.available()),
    ]
    return {e.name: e for e in out}


_ENTRIES = _entries()
#: Every tag of the catalogue, in order of first use.
TAGS = tuple(dict.fromkeys(t for e in _ENTRIES.values() for t in e.tags))


# ----------------------------------------------------------------------------------------------
# the queries


def available(tag: str | None = None) -> tuple[str, ...]:
    """The catalogue's names (with ``tag``: those that carry it), in the catalogue's order.

    Tags (:data:`TAGS`): ``"paper"`` (the paper's cases), ``"study"`` (what ``tdcontrol
    reproduce`` runs; the robot ones with ``--robots``), ``"joint-space"``, ``"task-space"``,
    ``"two-link"``, ``"robot"`` and ``"mujoco"`` (needs ``tdcontrol[robots]`` to run), the arm
    (``"panda"``, ``"ur5"``, ``"iiwa"``), the kind (``"payload"``, ``"tracking"``,
    ``"circle"``) and ``"noise"`` (measurement noise).

    Raises:
        ParameterError: an unknown tag (the valid ones are listed).
    """
    if tag is None:
        return tuple(_ENTRIES)
    tag = v.check_choice("cases.available", "tag", tag, TAGS)
    return tuple(name for name, e in _ENTRIES.items() if tag in e.tags)


def load(name: str, controller: str, **overrides) -> Case:
    """Case ``name`` of the catalogue with ``controller`` and ``overrides``, checked but not
    run.

    Args:
        name: one of :func:`available`.
        controller: one of the case's controllers (:attr:`Case.controllers`), or on the
            paper's cases and the joint-space robot scenarios a comparison baseline too
            (``pid``, ``pd-gravity``, ``pd-ndob``, ``tde-sta``: docs/baselines.md), which their
            functions run by name but the studies leave out (on the paper's cases also a law
            registered with :func:`tdcontrol.controllers.register`).
        **overrides: what the case's function takes (:func:`tdcontrol.cases.paper.run`,
            :func:`tdcontrol.cases.scenarios.run_scenario`,
            :func:`tdcontrol.cases.task_space.run_cartesian`): gains by their paper names, run,
            arm or scenario settings.

    Raises:
        ParameterError: an unknown case, controller or override (the valid ones are listed),
            an override that does not apply to the controller, or one that changes what the
            case fixes (``noise_variant`` of ``case2`` and ``case2-noiseB``); for the paper's
            cases, a value out of range too.
    """
    own = "cases.load"
    name = v.check_choice(own, "name", name, _ENTRIES)
    entry = _ENTRIES[name]
    own = f"cases.load({name!r})"
    controller = v.check_choice(own, "controller", controller,
                                entry.controllers if entry.accepts is None else entry.accepts())
    _check_fixed(own, entry, overrides)
    settings = {**entry.fixed, **overrides}
    entry.check(own, controller, settings)
    return Case(name=name, controller=controller, tags=entry.tags, title=entry.title,
                controllers=tuple(entry.controllers), overrides=MappingProxyType(settings),
                joints=entry.joints, paper_case=entry.paper_case)


def _entry(owner: str, name: str) -> _Entry:
    return _ENTRIES[v.check_choice(owner, "name", name, _ENTRIES)]


def controllers(name: str) -> tuple[str, ...]:
    """The controllers case ``name`` runs, in table order.

    Raises:
        ParameterError: an unknown case (the valid ones are listed).
    """
    return tuple(_entry("cases.controllers", name).controllers)


def joints(name: str) -> int:
    """The number of joints of the arm of case ``name`` (of its per-joint metrics)."""
    return _entry("cases.joints", name).joints


def override_names(name: str) -> tuple[str, ...]:
    """Every override case ``name`` takes with one of its controllers (a gain applies only to
    the controllers that have it; :func:`load` checks that)."""
    return tuple(sorted(_entry("cases.override_names", name).overrides()))


def paper_case(name: str) -> int | None:
    """The paper's case number (1, 2 or 3) of a paper entry of the catalogue, else None."""
    return _entry("cases.paper_case", name).paper_case
