"""Deprecated location; use :mod:`tdcontrol.cases.paper`. This module re-exports its public names
and will be removed in the next release."""

from .cases.paper import *  # noqa: F403
from .cases.paper import __all__  # noqa: F401
