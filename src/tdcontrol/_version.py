"""The installed version of tdcontrol, read once from the package metadata.

Modules that write the version into their outputs import it from here, never from the package
root (no module of tdcontrol imports ``tdcontrol`` itself).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("tdcontrol")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
