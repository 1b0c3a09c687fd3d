"""Reading TOML (run files, sweep specs): the standard library's ``tomllib``, or ``tomli`` on
Python 3.10, behind one name."""

import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["tomllib", "TOMLDecodeError", "load", "loads"]

TOMLDecodeError = tomllib.TOMLDecodeError
load = tomllib.load
loads = tomllib.loads
