"""Verifying the chunk files of a sweep store before they are trusted.

A sweep directory holds ``sweep.json`` and ``runs/chunk-NNNNNN.parquet``, chunk ``c`` holding
runs ``c * chunk_size`` to ``(c + 1) * chunk_size - 1``. A file name proves nothing: a chunk may
be truncated, empty, copied from another sweep, written with another chunk size, or edited.
:func:`scan_chunks` reads every chunk file and accepts it only if it is readable, carries this
sweep's spec hash, chunk size and its own index in its metadata, holds exactly the run numbers
its index stands for (no more, no fewer, in order) and has the schema of the other chunks. So a
resumed sweep re-runs exactly the chunks that are not sound, and a reader never returns a row
twice or a row of another sweep.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ChunkScan", "scan_chunks", "chunk_metadata", "CHUNK_PATTERN"]

CHUNK_PATTERN = re.compile(r"chunk-(\d{6})\.parquet")


@dataclass(frozen=True)
class ChunkScan:
    """What :func:`scan_chunks` found.

    Attributes:
        good: chunk index -> path, for the chunks that passed every check.
        bad: ``(file name, reason)`` of every chunk file that did not (skipped by readers;
            a resumed sweep moves them to ``runs/rejected/`` and re-runs their chunks).
    """

    good: dict
    bad: tuple

    def describe_bad(self) -> str:
        """One sentence listing the rejected files and why."""
        return "; ".join(f"{name}: {reason}" for name, reason in self.bad)


def chunk_metadata(pq, path: Path) -> dict:
    """The ``tdcontrol.*`` entries of a chunk's schema metadata (its footer only)."""
    meta = pq.read_schema(path).metadata or {}
    return {k.decode(errors="replace"): v.decode(errors="replace") for k, v in meta.items()
            if k.startswith(b"tdcontrol.")}


def scan_chunks(pq, runs_dir: Path, *, spec_hash: str, chunk_size: int,
                n_runs: int) -> ChunkScan:
    """Check every ``chunk-*.parquet`` file in ``runs_dir`` against the sweep it should belong
    to (see the module docstring).

    Args:
        pq: ``pyarrow.parquet``.
        runs_dir: the sweep's ``runs`` directory.
        spec_hash, chunk_size, n_runs: the sweep's.
    """
    good, bad = {}, []
    reference = None
    n_chunks = -(-n_runs // chunk_size)
    for path in sorted(runs_dir.glob("chunk-*.parquet")):
        match = CHUNK_PATTERN.fullmatch(path.name)
        if match is None:
            bad.append((path.name, "not a chunk name of tdcontrol"))
            continue
        c = int(match.group(1))
        if c >= n_chunks:
            bad.append((path.name, f"beyond the last chunk ({n_chunks - 1}) of this sweep"))
            continue
        reason, schema = _check(pq, path, c, spec_hash, chunk_size, n_runs, reference)
        if reason is None:
            good[c] = path
            reference = reference if reference is not None else schema
        else:
            bad.append((path.name, reason))
    return ChunkScan(good=good, bad=tuple(bad))


def _check(pq, path, c, spec_hash, chunk_size, n_runs, reference):
    """``(None, schema)`` for a sound chunk, else ``(reason, None)``."""
    try:
        meta = chunk_metadata(pq, path)
        table = pq.read_table(path)
    except Exception as exc:  # noqa: BLE001 - any failure to parse means "not sound"
        return f"unreadable ({type(exc).__name__}: {_short(exc)})", None
    got_hash = meta.get("tdcontrol.spec_hash")
    if got_hash != spec_hash:
        return (f"from another sweep (spec hash {str(got_hash)[:12]}, this sweep "
                f"{spec_hash[:12]})"), None
    if meta.get("tdcontrol.chunk_size") != str(chunk_size):
        return (f"written with chunk size {meta.get('tdcontrol.chunk_size')}, this sweep uses "
                f"{chunk_size}"), None
    if meta.get("tdcontrol.chunk") != str(c):
        return f"holds chunk {meta.get('tdcontrol.chunk')}, not chunk {c}", None
    lo, hi = c * chunk_size, min((c + 1) * chunk_size, n_runs)
    if table.num_rows != hi - lo:
        return f"has {table.num_rows} rows, expected {hi - lo}", None
    if "run" not in table.column_names:
        return "has no 'run' column", None
    if table.column("run").to_pylist() != list(range(lo, hi)):
        return f"does not hold runs {lo} to {hi - 1} in order", None
    schema = table.schema.remove_metadata()
    if reference is not None and not schema.equals(reference):
        return "has columns of other names or types than the other chunks", None
    return None, schema


def _short(exc, limit=120):
    text = str(exc)
    return text if len(text) <= limit else text[:limit - 3] + "..."
