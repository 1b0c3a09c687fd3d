"""Deprecated location; use :mod:`tdcontrol.studies.report`. This module re-exports its public names
and will be removed in the next release."""

from .studies.report import *  # noqa: F403
from .studies.report import __all__  # noqa: F401
