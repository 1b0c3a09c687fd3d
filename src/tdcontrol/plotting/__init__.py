"""Figures of results and of studies: the only part of tdcontrol that imports matplotlib.

:mod:`~tdcontrol.plotting.figures` draws runs (the paper's nine-panel overview and zoom, the
n-joint figures of the robot scenarios); :mod:`~tdcontrol.plotting.task_space` the end effector
of task-space runs; :mod:`~tdcontrol.plotting.studies` draws sweeps and tuning;
:mod:`~tdcontrol.plotting.design` the verification of a new robot's design;
:mod:`~tdcontrol.plotting.deploy` the real-time loop check and delay studies. Figures are
built on :class:`matplotlib.figure.Figure` directly (never ``pyplot``), so drawing never
touches a global state or a display.
"""

from .deploy import delay_figure, rt_check_figure
from .design import design_figure
from .figures import (
    FORMATS,
    STYLE,
    case_figure,
    joint_overview_figure,
    joint_zoom_figure,
    png_bytes,
    result_figure,
    save_figure,
    zoom_figure,
)
from .studies import (
    heatmap_figure,
    metric_figure,
    optuna_history_figure,
    pareto_figure,
    tuning_step_figure,
)
from .task_space import end_effector_figure

__all__ = ["FORMATS", "STYLE", "case_figure", "zoom_figure", "joint_overview_figure",
           "joint_zoom_figure", "result_figure", "metric_figure", "heatmap_figure",
           "tuning_step_figure", "optuna_history_figure", "pareto_figure",
           "end_effector_figure", "design_figure", "rt_check_figure", "delay_figure",
           "save_figure", "png_bytes"]
