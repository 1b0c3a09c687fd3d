"""The robot arms and their scenarios in one place, ``tdcontrol.robots`` of the README (public,
not deprecated): the catalogue (:func:`load`, :func:`available`, :func:`info`) lives in
:mod:`tdcontrol.plants.robots`, the scenarios (:func:`run`, :func:`scenarios`) in
:mod:`tdcontrol.cases.scenarios`. This module re-exports both."""

from .cases.scenarios import available as scenarios
from .cases.scenarios import run_scenario as run
from .plants.robots import RobotInfo, available, iiwa14_urdf, info, load

__all__ = ["RobotInfo", "available", "info", "load", "iiwa14_urdf", "scenarios", "run"]
