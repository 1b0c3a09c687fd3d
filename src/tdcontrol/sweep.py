"""Deprecated location; use :mod:`tdcontrol.studies.sweep`. This module re-exports its public names
and will be removed in the next release."""

from .studies.sweep import *  # noqa: F403
from .studies.sweep import __all__  # noqa: F401
