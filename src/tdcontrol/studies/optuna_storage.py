"""Optuna storage under contention: opening a study that several processes start at once,
waiting out a locked SQLite file, failing cleanly, and never showing a password.

Optuna's relational storage raises SQLAlchemy's errors (or wraps them into
``StorageInternalError``) with messages of several lines that quote SQL and the database URL,
password included. Everything here reduces them to one line without secrets, as a
:class:`~tdcontrol.errors.StorageError`.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import threading
import time
from collections.abc import Callable
from urllib.parse import unquote

from ..errors import StorageError

__all__ = ["redact", "one_line", "make_storage", "owned_storage_class", "open_study", "retry",
           "owner_tag", "fail_orphans", "signals_deferred", "in_memory", "SQLITE_LOCK_TIMEOUT",
           "ATTEMPTS"]

#: Seconds a SQLite connection waits for another process's lock before it gives up.
SQLITE_LOCK_TIMEOUT = 30.0
#: Attempts of one storage operation (with a growing pause between them) before giving up.
ATTEMPTS = 4
_PAUSE = 0.5  # seconds before the second attempt; doubled for each further one
_CREDENTIALS = re.compile(r"(?P<head>[A-Za-z][A-Za-z0-9+.\-]*://[^/@:\s]*):(?P<secret>[^@\s]*)@")


def redact(text: str) -> str:
    """``text`` with the password of every URL in it replaced by ``***``
    (``postgresql://me:pw@host/db`` -> ``postgresql://me:***@host/db``)."""
    return _CREDENTIALS.sub(lambda m: f"{m['head']}:***@", str(text))


_SQLITE = re.compile(r"sqlite(?:\+\w+)?://(?P<rest>.*)\Z", re.IGNORECASE | re.DOTALL)


def in_memory(url: str) -> bool:
    """Whether ``url`` names an in-memory SQLite database (``sqlite://``, ``sqlite:///``,
    ``sqlite:///:memory:``, a ``file::memory:`` or ``mode=memory`` URI): one that vanishes
    with the process, so a study stored there cannot be resumed by the next run."""
    m = _SQLITE.match(str(url).strip())
    if m is None:
        return False
    rest = m["rest"]
    path, _, query = (rest[1:] if rest.startswith("/") else rest).partition("?")
    query = query.lower()
    return (path in ("", ":memory:") or path.startswith(("file::memory:", ":memory:"))
            or "mode=memory" in query.replace(" ", ""))


def _secrets_of(url: str) -> list[str]:
    return [s for m in _CREDENTIALS.finditer(url) for s in {m["secret"], unquote(m["secret"])}
            if s]


def one_line(exc: BaseException, url: str = "") -> str:
    """The first line of ``exc``'s message, whitespace collapsed, every password of ``url`` (in
    any form) and of any URL in the message hidden: what the command line may print."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    text = redact(" ".join(text.split()))
    for secret in _secrets_of(url):
        text = text.replace(secret, "***")
    return f"{type(exc).__name__}: {text}"


def make_storage(optuna, url: str):
    """The storage object for ``url``: one whose trials are born tagged with their owner
    (:func:`owned_storage_class`); for SQLite, its connections wait
    :data:`SQLITE_LOCK_TIMEOUT` seconds for a lock held by another process (the driver's
    default is 5 s) instead of failing at once."""
    kwargs = ({"engine_kwargs": {"connect_args": {"timeout": SQLITE_LOCK_TIMEOUT}}}
              if url.startswith("sqlite:") else {})
    return owned_storage_class(optuna)(url, **kwargs)


_OWNED_CLASSES: dict = {}


def owned_storage_class(optuna):
    """Optuna's relational storage, with every trial it creates tagged with this process as
    its owner (user attribute ``tdcontrol_owner``, :func:`owner_tag`) in the same write.

    A trial created and tagged in two writes is left untagged when the process is killed
    between them (SIGKILL cannot wait), and :func:`fail_orphans` cannot tell that it is an
    orphan. A waiting trial (the enqueued first one) becomes RUNNING in a write of its own;
    it is tagged right after, which leaves that one window for that one trial.
    """
    cls = _OWNED_CLASSES.get(id(optuna))
    if cls is not None:
        return cls
    import datetime

    base = optuna.storages.RDBStorage
    running = optuna.trial.TrialState.RUNNING

    class OwnedTrialsStorage(base):
        def _create_new_trial(self, study_id, template_trial=None):
            if template_trial is None:  # a new RUNNING trial (study.ask)
                template_trial = optuna.trial.FrozenTrial(
                    number=-1, state=running, value=None, values=None,
                    datetime_start=datetime.datetime.now(), datetime_complete=None,
                    params={}, distributions={}, user_attrs={"tdcontrol_owner": owner_tag()},
                    system_attrs={}, intermediate_values={}, trial_id=-1)
            return super()._create_new_trial(study_id, template_trial)

        def set_trial_state_values(self, trial_id, state, values=None):
            changed = super().set_trial_state_values(trial_id, state, values)
            if changed and state == running:  # a waiting trial popped
                self.set_trial_user_attr(trial_id, "tdcontrol_owner", owner_tag())
            return changed

    _OWNED_CLASSES[id(optuna)] = OwnedTrialsStorage
    return OwnedTrialsStorage


def _storage_error(optuna, exc) -> bool:
    """Whether ``exc`` is a fault of the storage (lock, connection, race), worth a retry."""
    if isinstance(exc, optuna.exceptions.StorageInternalError | optuna.exceptions.
                  DuplicatedStudyError):
        return True
    try:
        import sqlalchemy.exc
    except ImportError:  # pragma: no cover - Optuna's RDB storage needs SQLAlchemy
        return False
    return isinstance(exc, sqlalchemy.exc.OperationalError | sqlalchemy.exc.IntegrityError)


def retry(optuna, what: str, fn: Callable, url: str, *, attempts: int | None = None,
          pause: float | None = None):
    """``fn()``, tried again after a pause when the storage fails (a lock held too long, a
    dropped connection, two processes creating the same study or tables at once). SIGINT and
    SIGTERM wait until an attempt is over (:func:`signals_deferred`): a lock can make that up
    to :data:`SQLITE_LOCK_TIMEOUT` seconds.

    Raises:
        StorageError: every attempt failed; one line naming ``what``, without secrets.
    """
    attempts = ATTEMPTS if attempts is None else attempts
    wait = _PAUSE if pause is None else pause
    for k in range(attempts):
        try:
            # Interrupts wait for the end of an attempt (a write is done or undone whole);
            # the pause between attempts stays interruptible.
            with signals_deferred():
                return fn()
        except Exception as exc:  # noqa: BLE001 - sorted by _storage_error just below
            if not _storage_error(optuna, exc):
                raise
            if k == attempts - 1:
                raise StorageError(f"Optuna storage {redact(url)}: cannot {what} after "
                                   f"{attempts} attempts: {one_line(exc, url)}") from None
            time.sleep(wait)
            wait *= 2


def open_study(optuna, url: str, *, study_name: str, directions, sampler):
    """Create the study or load it if it exists, safe against another process doing the same
    at the same moment (both then load the one study)."""
    def create():
        # Inside the retried block: building the storage already reads (and may create) the
        # tables, which a lock or a second process doing the same can make fail.
        storage = make_storage(optuna, url)
        return optuna.create_study(storage=storage, study_name=study_name,
                                   directions=directions, load_if_exists=True, sampler=sampler)

    return retry(optuna, f"open study {study_name!r}", create, url)


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT and SIGTERM back while the block runs, and act on them after it.

    For storage writes (the storage creating a trial and the caller recording whose it is, a
    tell, a user attribute): an interrupt in the middle of one would leave a trial RUNNING that
    no one knows to mark failed, or a database session broken half-way through a commit, so
    that marking the trial failed fails too.

    The signals are caught by Python handlers that only note them; on leaving the block the
    previous handlers are put back and called for what was noted (SIGINT's default raises
    ``KeyboardInterrupt``). Blocking the signals with ``pthread_sigmask`` is not enough: it
    holds them in the calling thread only, and the kernel hands a process-directed signal to
    any thread that does not block it (numba's worker threads in ``tune``), whose C handler then
    makes the main thread raise anyway. Python handlers can only be set in the main thread;
    elsewhere the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.signal(signum, lambda signum, frame: noted.append(signum))
                for signum in held}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(noted):  # each signal once, in the order they came
            _deliver(signum, previous[signum])


def _deliver(signum: int, handler) -> None:
    """Act on ``signum`` as ``handler`` (a previous ``signal.signal`` value) would have."""
    if callable(handler):
        handler(signum, None)
    elif handler == signal.SIG_DFL:
        signal.raise_signal(signum)
    # SIG_IGN (or None, a handler not set from Python): nothing to do


def owner_tag() -> str:
    """``host:pid`` of this process, recorded on each trial it asks for."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _gone(tag) -> bool:
    """Whether the process that ``tag`` names ran on this host and no longer exists."""
    host, _, pid = str(tag).rpartition(":")
    if host != socket.gethostname() or not pid.isdigit() or os.name != "posix":
        return False
    try:
        os.kill(int(pid), 0)  # signal 0: a check only, nothing is sent
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def fail_orphans(optuna, study, url: str) -> list[int]:
    """Mark FAIL the trials left RUNNING by processes of this host that no longer exist (a
    killed ``tune``, or one whose last write met a lock it could not wait out).

    Returns:
        The numbers of the trials marked.
    """
    running = optuna.trial.TrialState.RUNNING
    marked = []
    for t in study.get_trials(deepcopy=False, states=(running,)):
        if _gone(t.user_attrs.get("tdcontrol_owner")):
            retry(optuna, f"mark orphaned trial {t.number} failed",
                  lambda n=t.number: study.tell(n, state=optuna.trial.TrialState.FAIL), url)
            marked.append(t.number)
    return marked
