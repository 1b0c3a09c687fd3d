"""tdcontrol: model-free trajectory tracking control of robot manipulators.

Time delay control (TDC) with (adaptive) nonsingular terminal sliding modes, the plants to test
it on, a fast sampled-data simulator, metrics, figures and the paper's study.

The package is built in layers, each a folder whose modules import only the layers below:
the core (``controllers``, ``plants``, ``trajectories``, ``signals``, ``tde``, ``metrics``,
``analysis``, ``simulation``, ``deploy``), then ``cases`` (the paper's cases, robot scenarios,
run files), ``plotting`` (the only importer of matplotlib), ``studies`` (runner, reproduce,
sweeps, tuning, report) and ``cli``.
"""

import importlib
import sys
import warnings

# _cli_signals first (it sorts first, and the names are imported in order): when the process is
# the tdcontrol command, a signal during the seconds of imports below is one line, not a
# traceback.
from . import _cli_signals, analysis, errors, metrics, signals, tde, trajectories  # noqa: F401
from ._version import __version__
from .cases import paper
from .cases import run_files as config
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
from .simulation import (
    BatchResult,
    ElasticJoint,
    LuGre,
    PlantEffects,
    Result,
    RunInfo,
    Stribeck,
    TorqueRipple,
    simulate,
    simulate_batch,
)
from .trajectories import PiecewiseLinear, QuinticViaPoints, SampledTrajectory, Sinusoid

# ``tdcontrol.paper`` is the paper's module itself, as an attribute and as an import path:
# ``import tdcontrol.paper`` finds it here and neither loads another module nor rebinds the name.
sys.modules[__name__ + ".paper"] = paper

# Loaded on first use: plotting imports matplotlib, studies and robots pull in more than a
# simulation needs.
_LAZY = {"plotting": ".plotting", "studies": ".studies", "robots": ".robots",
         "tuning": ".studies.tuning", "cases": ".cases", "simulation": ".simulation",
         "controllers": ".controllers", "plants": ".plants", "deploy": ".deploy"}
#: Deprecated old locations and their new modules: as attributes (``tdcontrol.study``) they warn
#: here, imported as modules (``import tdcontrol.study``) their re-export files warn.
_DEPRECATED = {"study": "tdcontrol.studies.reproduce", "sweep": "tdcontrol.studies.sweep"}


def __getattr__(name):
    if name in _LAZY:
        return importlib.import_module(_LAZY[name], __name__)
    if name in _DEPRECATED:
        new = _DEPRECATED[name]
        warnings.warn(f"tdcontrol.{name} is deprecated and will be removed in the next release; "
                      f"use {new}", DeprecationWarning, stacklevel=2)
        return importlib.import_module(new)
    raise AttributeError(f"module 'tdcontrol' has no attribute {name!r}")


__all__ = [
    "__version__",
    "analysis", "config", "errors", "metrics", "paper", "signals", "tde", "trajectories",
    "Controller", "TDC", "NTSM", "CNTSM", "ANTSM", "ComputedTorque",
    "Plant", "TwoLinkArm",
    "QuinticViaPoints", "PiecewiseLinear", "Sinusoid", "SampledTrajectory",
    "SineDisturbance", "StepDisturbance", "SumDisturbance", "CallableDisturbance",
    "MeasurementNoise",
    "simulate", "Result", "RunInfo", "simulate_batch", "BatchResult",
    "PlantEffects", "Stribeck", "LuGre", "TorqueRipple", "ElasticJoint",
    "TdcontrolError", "ParameterError", "ParameterTypeError", "ShapeError",
    "MissingDependency", "SimulationDiverged", "MeasurementError", "ResultFileError",
]
