"""Cases: the paper's study (:mod:`~tdcontrol.cases.paper`), the robot scenarios on MuJoCo arms
(:mod:`~tdcontrol.cases.scenarios`), their task-space forms (:mod:`~tdcontrol.cases.task_space`:
the paper's arm in Cartesian space, ``panda-circle``) and run files in TOML
(:mod:`~tdcontrol.cases.run_files`).

A case turns names and overrides into the objects the core simulates (plant, controller,
trajectory, disturbance, noise); it draws nothing and writes nothing.

Every case by name (:mod:`~tdcontrol.cases.catalogue`): :func:`load` ``(name, controller,
**overrides)`` gives a frozen :class:`Case` whose ``run()`` is the case's own run,
:func:`available` ``(tag=None)`` lists the names.

Typed settings (:mod:`~tdcontrol.cases.settings`): :class:`PaperSettings` and
:class:`ScenarioSettings`, frozen dataclasses with ``replace(**overrides)``, are what
``Case.settings``, :func:`~tdcontrol.cases.paper.case_settings` and
:func:`~tdcontrol.cases.scenarios.scenario_settings` give.
"""

from . import catalogue, paper, run_files, scenarios, settings, task_space
from .catalogue import Case, available, load
from .settings import PaperSettings, ScenarioSettings

__all__ = ["paper", "run_files", "scenarios", "task_space", "catalogue", "settings", "Case",
           "available", "load", "PaperSettings", "ScenarioSettings"]
