"""Opening an input file without trusting what the path names.

:func:`open_regular` opens a path for reading only when it is a regular file of a bounded size:
a FIFO would block the reader forever (``open`` waits for a writer), a device such as
``/dev/zero`` (or a link to one) would be read until memory runs out, and a directory is not a
file. The path is opened without blocking and the *opened* file is examined (``fstat``), so a
path that changes between a check and the open cannot slip through.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

__all__ = ["FileRefused", "open_regular"]


class FileRefused(Exception):
    """The path is not a regular file, or too large; the message says what it is."""


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path, max_bytes: int | None = None) -> BinaryIO:
    """Open ``path`` for reading in binary mode if it is a regular file (links followed) of at
    most ``max_bytes`` bytes.

    Raises:
        FileRefused: it is a directory, a FIFO, a device or a socket, or larger than
            ``max_bytes``.
        OSError: it cannot be opened (missing, no permission...).
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    fd = os.open(Path(path), flags)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileRefused(f"{path} is {_kind(st.st_mode)}, not a regular file")
        if max_bytes is not None and st.st_size > max_bytes:
            raise FileRefused(f"{path} has {st.st_size} bytes, more than the limit of "
                              f"{max_bytes}")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
