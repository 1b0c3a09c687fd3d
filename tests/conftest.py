"""Shared test helpers (``from conftest import make_result, run_cli, png_size, pixels``):
Result-like runs for the figure and report tests, the command line run in-process, PNG sizes.

Markers (pyproject.toml): ``slow``, ``robots`` (MuJoCo), ``scale`` (Optuna, Dask, pyarrow);
``pytest -m "not slow and not robots and not scale"`` is the quick subset.

numba's cache: one directory for the whole run and the runs after it, ``.pytest_cache/d/numba``
at the repository's root (pytest's own folder for plugin data: git-ignored, emptied by
``--cache-clear``), set below before numba is imported. It is an absolute path, so the test
process and every process it starts (they inherit ``os.environ``, whatever their working
directory) compile each kernel once and load it afterwards. A ``NUMBA_CACHE_DIR`` set in the
environment is kept (made absolute). A test of a cold cache gives its subprocess its own
``NUMBA_CACHE_DIR``; ``NUMBA_DISABLE_JIT`` subprocesses compile nothing."""

import contextlib
import io
import math
import os
import struct
import sys
from pathlib import Path
from types import SimpleNamespace

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ["NUMBA_CACHE_DIR"] = os.path.abspath(
    os.environ.get("NUMBA_CACHE_DIR") or os.path.join(_ROOT, ".pytest_cache", "d", "numba"))
if "numba" in sys.modules:  # imported before this file (by a plugin): re-read the environment
    sys.modules["numba"].core.config.reload_config()

import matplotlib  # noqa: E402  (after NUMBA_CACHE_DIR is set)
import numpy as np  # noqa: E402

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_configure(config):
    """pytest makes ``.pytest_cache`` (its ``.gitignore``, ``CACHEDIR.TAG``) before numba writes
    into it; without the cache plugin (``-p no:cacheprovider``) numba makes the folder."""
    if hasattr(config, "cache"):
        config.cache.mkdir("numba")


def make_result(t, error, *, tau=None, K_hat=None, h_gap=None, K_bounds=(2.0, 10.0)):
    """A Result-like object with the arrays the figures read: reference ``sin t`` on every
    joint, the given error, torque, adaptive gain and TDE error ``h - h_hat``."""
    n = error.shape[1]
    q_d = np.column_stack([np.sin(t)] * n)
    return SimpleNamespace(
        t=t, q=q_d - error, q_d=q_d, error=error,
        tau=np.zeros_like(error) if tau is None else tau,
        h=np.zeros_like(error) if h_gap is None else h_gap, h_hat=np.zeros_like(error),
        K_hat=np.full_like(error, np.nan) if K_hat is None else K_hat,
        settings={"controller": {"K_min": [K_bounds[0]] * n, "K_max": [K_bounds[1]] * n}})


def run_cli(argv):
    """``tdcontrol`` in this process: ``(status, stdout, stderr)``."""
    from tdcontrol import cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(argv)
    return status, out.getvalue(), err.getvalue()


def png_size(data) -> tuple[int, int]:
    """Width and height of a PNG given as bytes or a path; fails if it is not a PNG."""
    if isinstance(data, str | Path):
        data = Path(data).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG file"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def pixels(width, height, dpi=110):
    """The size of a figure of ``width`` x ``height`` inches saved at ``dpi``: Agg truncates to
    whole pixels."""
    return math.floor(width * dpi + 1e-6), math.floor(height * dpi + 1e-6)
