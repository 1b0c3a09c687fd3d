"""Execution of chunks of simulation runs: in this process, or on a Dask cluster.

A *chunk* is a list of run specifications and a *task* is one chunk handed to the runner
(:func:`tdcontrol.studies.run_chunk`, the one function that executes runs). :func:`map_chunks`
runs a stream of ``(key, chunk)`` tasks and yields ``(key, rows)`` as each finishes:

* with no scheduler and no local cluster, one after the other in this process, without importing
  Dask at all;
* with ``scheduler="tcp://HOST:PORT"``, on the workers of a running ``dask.distributed``
  scheduler (every worker must have tdcontrol installed);
* with ``n_workers=N``, on a ``LocalCluster`` of N single-threaded worker processes started for
  the call and shut down after it;
* with ``client=``, on the cluster of a ``distributed.Client`` you already hold (left open).

The runner is deterministic, so a chunk gives the same rows, bit for bit, wherever it runs.
When a worker dies, the scheduler hands its tasks to another worker: every key is yielded
exactly once, so a caller that stores one file per key neither loses nor duplicates rows.

>>> from tdcontrol.studies.distributed import map_chunks
>>> for key, rows in map_chunks(runner, [("chunk-0", specs0), ("chunk-1", specs1)],
...                             n_workers=2):
...     store(key, rows)
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from .. import _validate as v
from ..errors import MissingDependency, ParameterError

__all__ = ["map_chunks", "connect", "check_scheduler", "DEFAULT_RETRIES"]

#: How often a task that raised is resubmitted before the error reaches the caller. A worker
#: that dies is handled separately by the scheduler (its tasks move to other workers).
DEFAULT_RETRIES = 2

_ADDRESS = re.compile(r"^(tcp|tls|ws|wss|ucx)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})$")


def _import_distributed():
    """``distributed``, or :class:`MissingDependency` naming the extra to install."""
    try:
        import distributed
    except ImportError as exc:
        raise MissingDependency(
            "running on a Dask cluster needs dask.distributed, which is not installed; "
            "install it with: pip install 'tdcontrol[scale]'") from exc
    return distributed


def check_scheduler(address) -> str:
    """A scheduler address of the form ``tcp://HOST:PORT`` (also ``tls://``, ``ws://``,
    ``wss://``, ``ucx://``), returned unchanged.

    Raises:
        ParameterError: the address does not have that form or the port is not in [1, 65535].
    """
    if not isinstance(address, str):
        raise ParameterError(
            f"map_chunks.scheduler must be an address such as 'tcp://HOST:PORT', got "
            f"{v.fmt(address)}", owner="map_chunks", name="scheduler", value=address)
    match = _ADDRESS.match(address)
    if match is None or not 1 <= int(match.group(3)) <= 65535:
        raise ParameterError(
            f"map_chunks.scheduler must be an address such as 'tcp://HOST:PORT', got "
            f"{address!r}", owner="map_chunks", name="scheduler", value=address)
    return address


def map_chunks(fn: Callable[[Any], Any], tasks: Iterable[tuple[str, Any]], *,
               scheduler: str | None = None, n_workers: int | None = None, client=None,
               retries: int = DEFAULT_RETRIES, max_pending: int | None = None,
               ) -> Iterator[tuple[str, Any]]:
    """Apply ``fn`` to every chunk of ``tasks``, yielding ``(key, fn(chunk))`` as each finishes.

    Args:
        fn: the runner, a module-level function (Dask ships it to the workers by reference).
        tasks: ``(key, chunk)`` pairs with unique string keys; consumed lazily, so a long
            stream of chunks is never held in memory at once.
        scheduler: address ``tcp://HOST:PORT`` of a running Dask scheduler.
        n_workers: number of worker processes of a local Dask cluster started for this call.
        client: an existing ``distributed.Client`` to run on (not closed afterwards).
        retries: resubmissions of a task that raised, on Dask (>= 0).
        max_pending: tasks in flight at once on Dask; default twice the cluster's threads
            (at least 4). Bounds the memory of the driver and lets results stream in.

    At most one of ``scheduler``, ``n_workers`` and ``client`` may be given; with none of them
    the chunks run here, in order, and Dask is not imported.

    Yields:
        ``(key, result)`` pairs: in task order in-process, in completion order on Dask.

    Raises:
        ParameterError: more than one execution target, a bad address or count.
        MissingDependency: Dask is needed but not installed.
    """
    own = "map_chunks"
    given = [name for name, val in (("scheduler", scheduler), ("n_workers", n_workers),
                                     ("client", client)) if val is not None]
    if len(given) > 1:
        raise ParameterError(
            f"{own}: give at most one of scheduler, n_workers and client, got "
            f"{' and '.join(given)}", owner=own, name=given[1])
    if scheduler is not None:
        check_scheduler(scheduler)
    if n_workers is not None:
        n_workers = v.check_int(own, "n_workers", n_workers, lo=1)
    retries = v.check_int(own, "retries", retries, lo=0)
    if max_pending is not None:
        max_pending = v.check_int(own, "max_pending", max_pending, lo=1)
    if not given:
        return _map_here(fn, tasks)
    distributed = _import_distributed()
    return _map_dask(distributed, fn, tasks, scheduler, n_workers, client, retries, max_pending)


def _map_here(fn, tasks):
    for key, chunk in tasks:
        yield key, fn(chunk)


#: Where a local cluster listens unless told otherwise: loopback, reachable from this machine
#: only.
LOCAL_HOST = "127.0.0.1"

@contextmanager
def connect(*, scheduler: str | None = None, n_workers: int | None = None,
            host: str = LOCAL_HOST):
    """A context holding a ``distributed.Client`` for several :func:`map_chunks` calls.

    Yields None when neither ``scheduler`` nor ``n_workers`` is given (run in-process, Dask
    not imported); otherwise a client of the scheduler at ``scheduler``, or of a local cluster
    of ``n_workers`` single-threaded worker processes, closed (with the cluster) on exit.

    A local cluster listens on ``host`` only, its scheduler, workers and dashboard alike:
    loopback by default, so that nothing of it is reachable from the network; pass another
    interface's address to open it on purpose.

    >>> with connect(n_workers=2) as client:
    ...     rows = dict(map_chunks(runner, tasks, client=client))
    """
    own = "connect"
    if scheduler is not None and n_workers is not None:
        raise ParameterError(f"{own}: give at most one of scheduler and n_workers",
                             owner=own, name="n_workers")
    if scheduler is None and n_workers is None:
        yield None
        return
    if scheduler is not None:
        check_scheduler(scheduler)
    else:
        n_workers = v.check_int(own, "n_workers", n_workers, lo=1)
    distributed = _import_distributed()
    cluster = None
    if scheduler is not None:
        client = distributed.Client(scheduler, timeout="30s")
    else:
        # One thread per worker process: the runs hold the GIL in Python between compiled
        # loops. Port 0: any free port for the scheduler's HTTP server, so that two local
        # clusters never contend for the default 8787.
        # The dashboard is given the host explicitly: LocalCluster binds it to every
        # interface otherwise, even when the scheduler and workers are on loopback.
        if not isinstance(host, str) or not host or any(c in host for c in "/: "):
            raise ParameterError(f"{own}.host must be an interface address such as "
                                 f"'127.0.0.1', got {v.fmt(host)}", owner=own, name="host",
                                 value=host)
        cluster = distributed.LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, host=host,
            dashboard_address=f"{host}:0", silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _map_dask(distributed, fn, tasks, scheduler, n_workers, client, retries, max_pending):
    if client is None:
        with connect(scheduler=scheduler, n_workers=n_workers) as own_client:
            yield from _map_on(distributed, own_client, fn, tasks, retries, max_pending)
    else:
        yield from _map_on(distributed, client, fn, tasks, retries, max_pending)


def _map_on(distributed, client, fn, tasks, retries, max_pending):
    pending = {}
    try:
        if max_pending is None:
            threads = sum(client.nthreads().values()) or 1
            max_pending = max(4, 2 * threads)
        stream = iter(tasks)
        done = distributed.as_completed()

        def submit_next() -> bool:
            try:
                key, chunk = next(stream)
            except StopIteration:
                return False
            # pure=False: the key is ours (deterministic from the chunk), not a hash of the
            # arguments; Dask keeps the future alive until we have the result.
            future = client.submit(fn, chunk, key=key, pure=False, retries=retries)
            pending[future.key] = future
            done.add(future)
            return True

        while len(pending) < max_pending and submit_next():
            pass
        for future in done:
            result = future.result()
            key = future.key
            del pending[key]
            future.release()
            submit_next()
            yield key, result
    finally:
        for future in pending.values():
            future.cancel()
