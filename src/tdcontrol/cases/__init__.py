"""Cases: the paper's study (:mod:`~tdcontrol.cases.paper`), the robot scenarios on MuJoCo arms
(:mod:`~tdcontrol.cases.scenarios`), their task-space forms (:mod:`~tdcontrol.cases.task_space`:
the paper's arm in Cartesian space, ``panda-circle``) and run files in TOML
(:mod:`~tdcontrol.cases.run_files`).

A case turns names and overrides into the objects the core simulates (plant, controller,
trajectory, disturbance, noise); it draws nothing and writes nothing.
"""

from . import paper, run_files, scenarios, task_space

__all__ = ["paper", "run_files", "scenarios", "task_space"]
