"""Atomic file output: a file is either the complete old one, the complete new one, or absent.

Every writer of results (saved runs, figures, metrics, reports, sweep chunks) goes through
:func:`atomic_path`, so that an interrupted command never leaves a half-written file behind and
a rerun can trust every file it finds; the temporary files of writers that were killed are
removed by the next writer of the same file (:func:`remove_stale`).
"""

from __future__ import annotations

import glob
import os
import re
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "write_bytes", "write_text", "remove_stale"]

# The temporary name of :func:`atomic_path`: ``.<name>.<pid>.<8 hex digits>.tmp``.
_TMP_NAME = re.compile(r"\.(?P<name>.+)\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp")


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (POSIX; elsewhere assumed alive)."""
    if pid == os.getpid() or os.name != "posix":
        return True
    try:
        os.kill(pid, 0)  # signal 0: a check only, nothing is sent
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    return True


def remove_stale(path) -> int:
    """Remove the temporary files that writers of ``path`` left when they were killed.

    A writer stopped by SIGKILL, or by SIGTERM outside the command line's handler, never
    reaches the clean-up of :func:`atomic_path`; its temporary file is named after its
    process id, so a later writer of the same file removes it once that process is gone (a
    temporary of a writer still running is left alone).

    Returns:
        How many files were removed.
    """
    path = Path(path)
    removed = 0
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        match = _TMP_NAME.fullmatch(tmp.name)
        if match and match["name"] == path.name and not _alive(int(match["pid"])):
            tmp.unlink(missing_ok=True)
            removed += 1
    return removed


@contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a fresh temporary path beside ``path``; when the block ends normally the temporary
    file is flushed to disk and moved over ``path`` (:func:`os.replace`), otherwise it is removed.

    The name is unique per call (process id and a random token), so two writers of the same
    file never share a temporary file; the caller creates it (e.g. ``open(tmp, "xb")``), which
    gives it the permissions a plain ``open`` would.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "xb") as fh:
        fh.write(data)
    return Path(path)


def write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "x", encoding="utf-8", newline="") as fh:
        fh.write(text)
    return Path(path)
