"""Whether this process may fork a child now, and how many CPUs it may use.

A forked child starts as a copy of its parent, threads excepted: only the thread that forked
runs on in the child. Any lock another thread held at that moment stays held there forever,
so :func:`fork_unsafe_reason` refuses a fork

* where the platform has no ``fork`` start method (Windows; macOS offers it but its system
  libraries are not fork-safe, so only Linux and the BSDs fork here);
* when other Python threads run (a Jupyter kernel, a web server, a Dask worker): one of them
  may hold the lock of a stream, of logging or of matplotlib's renderer at the moment of the
  fork, and the child would wait for it forever;
* when numba has started its thread pool with a layer that is not fork-safe (``workqueue``,
  and GNU OpenMP's ``omp``; only ``tbb`` is): after a batch run (:func:`tdcontrol.paper.
  monte_carlo`) the pool's threads exist in the parent only;
* inside a daemonic process (a :mod:`multiprocessing` pool's worker), which may not have
  children.

Two places fork: the study's writers (:mod:`tdcontrol.studies._forked`) and the first
compilation of the fused loop (:mod:`tdcontrol.simulation._compile_ahead`).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading

__all__ = ["fork_unsafe_reason", "available_cpus"]


def available_cpus() -> int:
    """The number of CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this platform
        return os.cpu_count() or 1


def _numba_threading_layer() -> str | None:
    """The threading layer numba has started (None when no parallel kernel ran yet)."""
    parallel = sys.modules.get("numba.np.ufunc.parallel")
    if parallel is None or not getattr(parallel, "_is_initialized", False):
        return None
    return getattr(parallel, "_threading_layer", None) or "unknown"


def fork_unsafe_reason() -> str | None:
    """Why forking worker processes is not safe in this process now, or None when it is."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return f"worker processes are only forked on Linux and the BSDs, not on {sys.platform}"
    if "fork" not in multiprocessing.get_all_start_methods():
        return "this Python has no 'fork' start method"
    if multiprocessing.current_process().daemon:
        return "a daemonic process may not start worker processes"
    if threading.active_count() > 1:
        return f"{threading.active_count() - 1} other Python thread(s) are running"
    layer = _numba_threading_layer()
    if layer is not None and layer != "tbb":
        return f"numba's {layer!r} threading layer has started threads (not fork-safe)"
    return None
