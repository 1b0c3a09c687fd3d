"""Deprecated location; use
:mod:`tdcontrol.studies.distributed`. This module re-exports its public names
and will be removed in the next release."""

from .studies.distributed import *  # noqa: F403
from .studies.distributed import __all__  # noqa: F401
