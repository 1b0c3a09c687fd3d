"""Shared test helpers (``from conftest import make_result, run_cli, png_size, pixels``):
Result-like runs for the figure and report tests, the command line run in-process, PNG sizes;
``TWO_HINGE_XML``, a two-joint MuJoCo arm.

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

# A shell without job control starts a background job with SIGINT ignored, and a process
# inherits that across exec: Python then installs no KeyboardInterrupt handler, and the tests
# of what an interrupt does (in this process and in the commands they start) would see none.
import signal  # noqa: E402

if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import matplotlib  # noqa: E402  (after NUMBA_CACHE_DIR is set)
import numpy as np  # noqa: E402
from hypothesis import settings  # noqa: E402

# No wall-clock limit on a test: Hypothesis' default deadline (200 ms an example) fails an
# example that loads a compiled kernel on a busy machine, whatever the code does.
settings.register_profile("tdcontrol", deadline=None)
settings.load_profile("tdcontrol")

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_configure(config):
    """pytest makes ``.pytest_cache`` (its ``.gitignore``, ``CACHEDIR.TAG``) before numba writes
    into it; without the cache plugin (``-p no:cacheprovider``) numba makes the folder. With
    several xdist workers, the controller fills numba's cache first (:func:`_warm_kernels`)."""
    if hasattr(config, "cache"):
        config.cache.mkdir("numba")
    workers = _xdist_workers(config)
    if workers > 1 and not hasattr(config, "workerinput"):
        _warm_kernels(workers)


def _xdist_workers(config) -> int:
    """The number of xdist workers the session starts (0 without ``-n``)."""
    n = getattr(config.option, "numprocesses", None)  # xdist resolves "auto" before this
    if n in ("auto", "logical"):
        return os.cpu_count() or 1
    return int(n or 0)


def _warm_kernels(workers: int) -> None:
    """Compile the main kernels into the shared cache in ``workers`` processes at once
    (``tests/_warm_kernels.py``), before any worker starts: each kernel is compiled once, not
    once per worker. A warm cache makes this a second of loading."""
    import subprocess

    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_warm_kernels.py")
    parts = min(workers, 4)
    procs = [subprocess.Popen([sys.executable, script, str(i), str(parts)])
             for i in range(parts)]
    failed = [p.args for p in procs if p.wait() != 0]
    if failed:  # the tests then compile what they need, and fail where it is broken
        print(f"conftest: warming numba's cache failed: {failed}", file=sys.stderr)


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


#: A two-joint MuJoCo arm (hinges about y, 1 kg links 0.4 m apart), no torque limit in it.
TWO_HINGE_XML = ('<mujoco><worldbody><body name="a"><joint name="j0" type="hinge" axis="0 1 0"/>'
                 '<inertial pos="0.2 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>'
                 '<body name="b" pos="0.4 0 0"><joint name="j1" type="hinge" axis="0 1 0"/>'
                 '<inertial pos="0.2 0 0" mass="1" diaginertia="0.1 0.1 0.1"/></body></body>'
                 '</worldbody></mujoco>')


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
