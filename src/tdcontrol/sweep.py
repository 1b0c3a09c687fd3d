"""Deprecated location; use :mod:`tdcontrol.studies.sweep`. Importing this module warns
(``DeprecationWarning``); it re-exports the public names and will be removed in the next
release."""

import warnings

from .studies.sweep import *  # noqa: F403
from .studies.sweep import __all__  # noqa: F401

warnings.warn("tdcontrol.sweep is deprecated and will be removed in the next release; "
              "use tdcontrol.studies.sweep", DeprecationWarning, stacklevel=2)
