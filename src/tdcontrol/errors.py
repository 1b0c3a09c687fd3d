"""The exceptions tdcontrol raises.

Every error derives from :class:`TdcontrolError`; each subclass also derives from the builtin
exception a Python user would catch for that kind of fault (``ValueError`` for a bad value,
``TypeError`` for a wrong type, ``ImportError`` for a missing extra, ``RuntimeError`` for a
simulation that diverged), so ``except ValueError`` keeps working around tdcontrol calls.
"""

from __future__ import annotations

__all__ = [
    "TdcontrolError",
    "ParameterError",
    "ParameterTypeError",
    "ShapeError",
    "MissingDependency",
    "SimulationDiverged",
    "MeasurementError",
    "ResultFileError",
    "StorageError",
]


class TdcontrolError(Exception):
    """Root of every exception raised by tdcontrol."""


class ParameterError(TdcontrolError, ValueError):
    """A parameter has a value outside what is allowed.

    Attributes:
        owner: the class or function the parameter belongs to (``"ANTSM"``).
        name: the parameter's name (``"a"``).
        value: the offending value, as given.
    """

    def __init__(self, message: str, *, owner: str = "", name: str = "", value=None):
        super().__init__(message)
        self.owner = owner
        self.name = name
        self.value = value


class ParameterTypeError(TdcontrolError, TypeError):
    """A parameter has the wrong type (a string where a number is needed, say)."""

    def __init__(self, message: str, *, owner: str = "", name: str = "", value=None):
        super().__init__(message)
        self.owner = owner
        self.name = name
        self.value = value


class ShapeError(ParameterError):
    """An array has a shape that does not match the number of joints or the expected layout."""


class MissingDependency(TdcontrolError, ImportError):
    """An optional dependency is not installed; the message says which extra to install."""


class SimulationDiverged(TdcontrolError, RuntimeError):
    """A simulation left its bounds or produced NaN; ``result`` holds the samples before that."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class MeasurementError(TdcontrolError, ValueError):
    """A controller was handed a non-finite measurement."""


class ResultFileError(TdcontrolError, ValueError):
    """A saved result file is truncated, foreign or of an unknown format version."""


class StorageError(TdcontrolError, RuntimeError):
    """A study's database (Optuna storage) failed, after retries: locked, unreachable, or
    raced; the message is one line and never shows a password."""
