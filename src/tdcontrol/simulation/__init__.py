"""Simulation: :func:`simulate` (one run, one fused compiled loop), :func:`simulate_batch` (many
runs in parallel), and the records they return, :class:`Result` and :class:`BatchResult`."""

from ._loop import rk4_sample_two_link  # noqa: F401  (the two-link sample, for deploy.rt_check)
from .batch import BatchResult, simulate_batch
from .closed_loop import DEFAULT_BOUNDS, VELOCITY_SOURCES, simulate
from .effects import ElasticJoint, LuGre, PlantEffects, Stribeck, TorqueRipple
from .result import RESULT_FORMAT_VERSION, SERIES, STATUSES, Result, RunInfo
from .status import RunStatus

__all__ = ["simulate", "simulate_batch", "Result", "RunInfo", "BatchResult", "VELOCITY_SOURCES",
           "DEFAULT_BOUNDS", "SERIES", "STATUSES", "RESULT_FORMAT_VERSION", "RunStatus",
           "PlantEffects", "Stribeck", "LuGre", "TorqueRipple", "ElasticJoint"]
