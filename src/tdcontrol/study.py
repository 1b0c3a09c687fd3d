"""Deprecated location; use
:mod:`tdcontrol.studies.reproduce`. This module re-exports its public names
and will be removed in the next release."""

from .studies.reproduce import *  # noqa: F403
from .studies.reproduce import __all__  # noqa: F401
