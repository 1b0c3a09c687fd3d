"""Reading TOML (run files, sweep specs): the standard library's ``tomllib``, or ``tomli`` on
Python 3.10, behind one name; and reading a TOML file a user wrote without trusting it.

``tomllib`` alone lets through faults that escape as internal errors: a file that is not UTF-8
raises ``UnicodeDecodeError``, an array nested a thousand deep ``RecursionError``, and a huge
file is read whole. :func:`read_toml` turns each into a :class:`ParameterError` that names the
file and what is wrong.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ._files import FileRefused, open_regular
from .errors import ParameterError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["tomllib", "TOMLDecodeError", "load", "loads", "read_toml", "parse_toml",
           "MAX_TOML_BYTES", "MAX_TOML_DEPTH"]

TOMLDecodeError = tomllib.TOMLDecodeError
load = tomllib.load
loads = tomllib.loads

#: Largest TOML file read [bytes]; a run file or a sweep spec is a few kilobytes.
MAX_TOML_BYTES = 4 * 2**20
#: Deepest nesting of tables and arrays accepted (a spec needs three levels).
MAX_TOML_DEPTH = 32


def _error(owner: str, message: str) -> ParameterError:
    return ParameterError(f"{owner}: {message}" if owner else message, owner=owner, name="path")


def parse_toml(text: str, owner: str, where: str) -> dict:
    """Parse TOML ``text`` (from ``where``, for messages), bounded in nesting depth.

    Raises:
        ParameterError: not valid TOML, or nested deeper than :data:`MAX_TOML_DEPTH`.
    """
    # The parser recurses once per level: a thousand-deep array exhausts Python's stack and
    # raises RecursionError, which is caught here (the stack has unwound by then).
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _error(owner, f"{where} is not valid TOML: {exc}") from None
    except RecursionError:
        data = None
    if data is None or _depth(data) > MAX_TOML_DEPTH:
        raise _error(owner, f"{where} nests tables or arrays more than {MAX_TOML_DEPTH} "
                     "levels deep")
    return data


def _depth(value, level=0) -> int:
    if level > MAX_TOML_DEPTH:
        return level
    if isinstance(value, dict):
        return max((_depth(x, level + 1) for x in value.values()), default=level + 1)
    if isinstance(value, list):
        return max((_depth(x, level + 1) for x in value), default=level + 1)
    return level


def read_toml(path, owner: str) -> dict:
    """The TOML document in the file ``path``.

    Args:
        path: the file.
        owner: who reads it, the head of every message (``"load_spec"``); empty for none.

    Raises:
        ParameterError: the file is missing, a directory, larger than :data:`MAX_TOML_BYTES`,
            not UTF-8 text (the message gives the offset of the first bad byte), not valid
            TOML (with line and column), or nested too deep.
    """
    path = Path(path)
    try:
        # Only a regular file: a FIFO would block the read forever.
        with open_regular(path) as fh:
            raw = fh.read(MAX_TOML_BYTES + 1)
    except FileNotFoundError:
        raise _error(owner, f"no such file: {path}") from None
    except IsADirectoryError:
        raise _error(owner, f"{path} is a directory, not a TOML file") from None
    except FileRefused as exc:
        raise _error(owner, f"{exc}; a TOML file is a regular file") from None
    except OSError as exc:
        raise _error(owner, f"cannot read {path}: {exc.strerror or exc}") from None
    if len(raw) > MAX_TOML_BYTES:
        raise _error(owner, f"{path} is larger than {MAX_TOML_BYTES // 2**20} MiB; a TOML "
                     "file of tdcontrol is a few kilobytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _error(owner, f"{path} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                     f"{exc.start})") from None
    return parse_toml(text, owner, str(path))
