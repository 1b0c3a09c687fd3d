"""Deprecated location; use
:mod:`tdcontrol.cases.run_files`. This module re-exports its public names
and will be removed in the next release."""

from .cases.run_files import *  # noqa: F403
from .cases.run_files import __all__  # noqa: F401
