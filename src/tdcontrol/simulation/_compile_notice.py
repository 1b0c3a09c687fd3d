"""Whether a compiled kernel is about to be built, so that the progress display can say so.

numba compiles a kernel on its first call and keeps the machine code in its cache (``.nbi``
index and ``.nbc`` data files: ``NUMBA_CACHE_DIR``, or the ``__pycache__`` beside the source);
later processes load it in a fraction of a second. With an empty cache (a fresh install, or a
new version of the source) the first call takes tens of seconds. :func:`before_call`, called
just before a kernel runs, reads numba's own index of that kernel (numba's locator picks the
file, and its check of the source stamp and numba version decides whether it is current) and,
when it holds no entry, tells the progress display (:func:`tdcontrol._progress.compiling`).

Cheap on the warm path: nothing is read when no progress display is drawing, a kernel already
compiled in this process is known from its ``overloads``, and each kernel's index is read at
most once per process. Any fault reading the index counts as "cached": the notice is a
courtesy, never a failure.
"""

from __future__ import annotations

from .. import _progress

__all__ = ["before_call", "is_cold", "SECONDS"]

#: Rough compilation times [s] with an empty cache, measured on a shared 2-core machine:
#: the fused loop of ``simulate`` (``_loop.simulate_run_fx``: the paper's plant path, on two
#: cores (:mod:`._compile_ahead`), and the specialisation of every other path), the batch
#: kernels, MuJoCo's loop.
SECONDS = {"simulate_run_fx": 10, "simulate_run_fx_other_paths": 20, "_batch_kernel": 30,
           "lanes_kernel": 30, "run_engine_loop": 25}
_DEFAULT_SECONDS = 30
_checked: set = set()


def is_cold(dispatcher, args: tuple | None = None) -> bool:
    """Whether calling ``dispatcher`` (a numba ``@njit(cache=True)`` function) compiles it:
    nothing compiled in this process and no current entry in its cache index; with ``args``
    (the call's arguments), for their types: a kernel specialised on its arguments' types
    (the fused loop's plant paths) can be cached for one call and cold for the next. False
    when it cannot tell (no cache, a numba without these internals)."""
    try:
        if args is None:
            if dispatcher.overloads:
                return False
            return not dispatcher._cache._cache_file._load_index()
        sig = tuple(dispatcher.typeof_pyval(a) for a in args)
        if sig in dispatcher.overloads:
            return False
        # The index's keys are (argument types, target, code hashes).
        return all(key[0] != sig for key in dispatcher._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba internals: unknown means "do not announce"
        return False


def before_call(dispatcher, seconds: float | None = None, args: tuple | None = None) -> bool:
    """Tell the progress display drawing now (if any) that ``dispatcher`` is being compiled,
    for about ``seconds`` (default :data:`SECONDS` of its name), when its cache is cold (for
    the types of ``args``, when given: :func:`is_cold`). Returns whether it told one."""
    if not _progress.listening():
        return False
    if args is None:  # once per kernel and process
        if id(dispatcher) in _checked:
            return False
        _checked.add(id(dispatcher))
        if not is_cold(dispatcher):
            return False
    elif not is_cold(dispatcher, args):  # per call: cheap once its types are compiled here
        return False
    if seconds is None:
        seconds = SECONDS.get(getattr(dispatcher, "__name__", ""), _DEFAULT_SECONDS)
    return _progress.compiling(seconds)
