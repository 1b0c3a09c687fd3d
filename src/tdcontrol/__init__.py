"""tdcontrol: model-free trajectory tracking control of robot manipulators.

Time delay control (TDC) with (adaptive) nonsingular terminal sliding modes, the plants to test
it on, a fast sampled-data simulator, metrics, figures and the paper's study.
"""

from importlib.metadata import PackageNotFoundError, version

from . import config, errors, metrics, paper, signals, study, tde, trajectories
from .batch import BatchResult, simulate_batch
from .controllers import ANTSM, CNTSM, NTSM, TDC, ComputedTorque, Controller
from .errors import (
    MeasurementError,
    MissingDependency,
    ParameterError,
    ParameterTypeError,
    ResultFileError,
    ShapeError,
    SimulationDiverged,
    TdcontrolError,
)
from .plants import Plant, TwoLinkArm
from .signals import (
    CallableDisturbance,
    MeasurementNoise,
    SineDisturbance,
    StepDisturbance,
    SumDisturbance,
)
from .simulate import Result, simulate
from .trajectories import PiecewiseLinear, QuinticViaPoints, SampledTrajectory, Sinusoid


def __getattr__(name):
    # plotting imports matplotlib; load it only when someone asks for it.
    if name == "plotting":
        import importlib

        return importlib.import_module(".plotting", __name__)
    raise AttributeError(f"module 'tdcontrol' has no attribute {name!r}")


try:
    __version__ = version("tdcontrol")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = [
    "__version__",
    "config", "errors", "metrics", "paper", "signals", "study", "tde", "trajectories",
    "Controller", "TDC", "NTSM", "CNTSM", "ANTSM", "ComputedTorque",
    "Plant", "TwoLinkArm",
    "QuinticViaPoints", "PiecewiseLinear", "Sinusoid", "SampledTrajectory",
    "SineDisturbance", "StepDisturbance", "SumDisturbance", "CallableDisturbance",
    "MeasurementNoise",
    "simulate", "Result", "simulate_batch", "BatchResult",
    "TdcontrolError", "ParameterError", "ParameterTypeError", "ShapeError",
    "MissingDependency", "SimulationDiverged", "MeasurementError", "ResultFileError",
]
