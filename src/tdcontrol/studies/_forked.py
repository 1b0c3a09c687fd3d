"""Independent tasks in forked worker processes, where forking is safe; serially otherwise.

Writing a study draws one figure after another in one Python process; the sets are
independent, so on a machine with several cores they can be drawn side by side. Worker
processes are *forked*, never spawned: a forked child starts as a copy of the parent (the
study's results are already in its memory, nothing is pickled on the way in) and does not
import ``__main__`` again, so a user's script that calls
:func:`tdcontrol.studies.reproduce.reproduce` without an ``if __name__ == "__main__":`` guard
does not run itself once per worker.

Forking is only done where it is safe (:func:`tdcontrol._fork.fork_unsafe_reason`: Linux and
the BSDs, no other Python thread, no fork-unsafe numba thread pool, not in a daemonic process).

Results come back pickled; an exception raised by a task is raised again in the parent. When
a worker dies (killed, out of memory), the tasks it had not finished run again serially in the
parent, so nothing computed before is lost.
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from .._fork import available_cpus, fork_unsafe_reason

__all__ = ["fork_unsafe_reason", "available_cpus", "run_tasks"]

#: The task function of the running :func:`run_tasks`, inherited by the forked workers.
_TASK: Callable | None = None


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
