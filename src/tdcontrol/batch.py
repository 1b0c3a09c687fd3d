"""Deprecated location; use
:mod:`tdcontrol.simulation.batch`. This module re-exports its public names
and will be removed in the next release."""

from .simulation.batch import *  # noqa: F403
from .simulation.batch import __all__  # noqa: F401
