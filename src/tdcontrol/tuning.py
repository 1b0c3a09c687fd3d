"""Deprecated location; use :mod:`tdcontrol.studies.tuning`. This module re-exports its public names
and will be removed in the next release."""

from .studies.tuning import *  # noqa: F403
from .studies.tuning import __all__  # noqa: F401
