"""Deprecated location; use :mod:`tdcontrol.studies.reproduce`. Importing this module warns
(``DeprecationWarning``); it re-exports the public names and will be removed in the next
release."""

import warnings

from .studies.reproduce import *  # noqa: F403
from .studies.reproduce import __all__  # noqa: F401

warnings.warn("tdcontrol.study is deprecated and will be removed in the next release; "
              "use tdcontrol.studies.reproduce", DeprecationWarning, stacklevel=2)
