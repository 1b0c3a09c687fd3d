"""Cases: the paper's study (:mod:`~tdcontrol.cases.paper`), the robot scenarios on MuJoCo arms
(:mod:`~tdcontrol.cases.scenarios`) and run files in TOML (:mod:`~tdcontrol.cases.run_files`).

A case turns names and overrides into the objects the core simulates (plant, controller,
trajectory, disturbance, noise); it draws nothing and writes nothing.
"""

from . import paper, run_files, scenarios

__all__ = ["paper", "run_files", "scenarios"]
