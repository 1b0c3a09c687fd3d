"""Independent tasks in forked worker processes, where forking is safe; serially otherwise.

Writing a study draws one figure after another in one Python process; the sets are
independent, so on a machine with several cores they can be drawn side by side. Worker
processes are *forked*, never spawned: a forked child starts as a copy of the parent (the
study's results are already in its memory, nothing is pickled on the way in) and does not
import ``__main__`` again, so a user's script that calls
:func:`tdcontrol.studies.reproduce.reproduce` without an ``if __name__ == "__main__":`` guard
does not run itself once per worker.

Forking a process is only safe when no other thread could hold a lock the child needs, so
:func:`fork_unsafe_reason` refuses it:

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

Results come back pickled; an exception raised by a task is raised again in the parent. When
a worker dies (killed, out of memory), the tasks it had not finished run again serially in the
parent, so nothing computed before is lost.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

__all__ = ["fork_unsafe_reason", "available_cpus", "run_tasks"]

#: The task function of the running :func:`run_tasks`, inherited by the forked workers.
_TASK: Callable | None = None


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


def _call(index: int):
    return _TASK(index)


def run_tasks(task: Callable[[int], object], count: int, workers: int | None = None,
              on_done: Callable[[int], None] | None = None) -> tuple[list, int]:
    """``[task(0), ..., task(count - 1)]``, in forked worker processes when that is safe.

    Args:
        task: the work of one index; its result must be picklable.
        count: the number of tasks.
        workers: at most this many processes (None: one per available CPU); 1 runs serially.
        on_done: called in this process with the index of each task as it finishes.

    Returns:
        The results in index order and the number of processes that computed them (1 when
        serial).
    """
    global _TASK
    workers = available_cpus() if workers is None else workers
    workers = min(workers, count)
    results: list = [None] * count
    finished = [False] * count
    used = 1
    if workers > 1 and fork_unsafe_reason() is None:
        # A child flushes the standard streams when it ends: empty them first, or what the
        # parent had buffered would be written once per worker.
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
        _TASK = task
        try:
            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) \
                    as pool:
                futures = {pool.submit(_call, i): i for i in range(count)}
                used = workers
                for future in as_completed(futures):
                    i = futures[future]
                    results[i], finished[i] = future.result(), True
                    if on_done is not None:
                        on_done(i)
        except BrokenProcessPool:
            pass  # a worker died: what it left undone runs below
        finally:
            _TASK = None
    for i in range(count):
        if not finished[i]:
            results[i] = task(i)
            if on_done is not None:
                on_done(i)
    return results, used
