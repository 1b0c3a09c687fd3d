"""Deprecated location; use
:mod:`tdcontrol.cases.scenarios`. This module re-exports its public names
and will be removed in the next release."""

from .cases.scenarios import *  # noqa: F403
from .cases.scenarios import __all__  # noqa: F401
