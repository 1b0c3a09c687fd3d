"""Atomic file output: a file is either the complete old one, the complete new one, or absent.

Every writer of results (saved runs, figures, metrics, reports, sweep chunks) goes through
:func:`atomic_path`, so that an interrupted command never leaves a half-written file behind and
a rerun can trust every file it finds.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "write_bytes", "write_text"]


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
