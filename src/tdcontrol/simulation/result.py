"""The :class:`Result` of a simulation: time-major series, status, settings and run metadata,
saved to and loaded from ``.npz`` files."""

from __future__ import annotations

import importlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _atomic, _repr
from ..errors import MissingDependency, ParameterError, ParameterTypeError
from ._result_file import read_result_file

__all__ = ["Result", "RunInfo", "SERIES", "TASK_SERIES", "STATUSES", "RESULT_FORMAT_VERSION",
           "UNITS"]

RESULT_FORMAT_VERSION = 1
#: The time series of a :class:`Result`, in the order they are saved.
SERIES = ("t", "q", "dq", "q_d", "dq_d", "error", "tau", "h", "h_hat", "K_hat", "s")
#: End-effector series of task-space runs (None otherwise); files without them still load.
TASK_SERIES = ("x", "x_d")
#: The values of :attr:`Result.status`.
STATUSES = ("ok", "diverged")
#: The unit of each series (``df.attrs["units"]`` of :meth:`Result.to_pandas`).
UNITS = {"t": "s", "q": "rad", "dq": "rad/s", "q_d": "rad", "dq_d": "rad/s", "error": "rad",
         "tau": "N m", "h": "N m", "h_hat": "N m", "K_hat": "rad/s^2", "s": "rad", "x": "m",
         "x_d": "m"}


@dataclass(frozen=True)
class RunInfo:
    """What a run was made for, set when its :class:`Result` is built (never written into it
    afterwards): the paper case or robot scenario and the TDE set-up it used.

    Attributes:
        case: the paper's case, 1, 2 or 3, or None.
        noise_variant: ``"A"`` or ``"B"`` when the run has measurement noise, else None.
        label: the run's label (a run file's ``label``), or None.
        scenario: the robot scenario's settings (``name``, ``robot``, ``title``, ``windows``,
            ``torque_limit`` [N m], payload...), JSON-able, or None.
        tde: ``M_bar`` and its TDE condition (robot scenarios), JSON-able, or None.
    """

    case: int | None = None
    noise_variant: str | None = None
    label: str | None = None
    scenario: dict | None = None
    tde: dict | None = None

    #: The keys under which a run file and a metrics document carry these fields.
    KEYS = ("case", "noise_variant", "label", "scenario", "tde")

    def to_dict(self) -> dict:
        """The fields as a JSON-able dict, None-valued ones left out."""
        return {k: getattr(self, k) for k in self.KEYS if getattr(self, k) is not None}

    @classmethod
    def from_dict(cls, data) -> RunInfo:
        """The inverse of :meth:`to_dict`; unknown keys are ignored."""
        return cls(**{k: data[k] for k in cls.KEYS if data.get(k) is not None})


@dataclass(frozen=True, eq=False)
class Result:
    """The record of one simulation, time-major.

    Attributes:
        t: sample times [s], shape (N+1,).
        q, dq: true joint position [rad] and velocity [rad/s], shape (N+1, n).
        q_d, dq_d: reference [rad], [rad/s].
        error: ``q_d - q`` [rad] (true position, not the noisy measurement).
        tau: applied torque [N m], held from ``t[k]`` to ``t[k+1]``.
        h: true lumped dynamics of eq. (3), ``tau - M_bar ddq`` at ``t[k]`` [N m] (analysis
            only; NaN for the model-based baseline).
        h_hat: TDE of eq. (4) [N m] (NaN for the model-based baseline).
        K_hat: adaptive gain of eq. (10) (NaN for non-adaptive controllers).
        s: sliding variable of eq. (7) (NaN for laws without one).
        x, x_d: end-effector position [m] (of the true ``q``) and its reference, shape
            (N+1, 3), for runs of a task-space controller; None otherwise. In such a run
            ``q_d``, ``dq_d`` and ``error`` are NaN (the reference is Cartesian) and ``s``,
            ``K_hat`` have one column per task coordinate.
        status: ``"ok"`` or ``"diverged"``; message: what happened, where and when.
        wall_time: seconds the run took; settings: everything that made it (JSON-able).
        info: what the run was made for (:class:`RunInfo`: case, scenario, TDE set-up).

    A diverged run keeps the samples up to and including the one where it stopped.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    error: np.ndarray
    tau: np.ndarray
    h: np.ndarray
    h_hat: np.ndarray
    K_hat: np.ndarray
    s: np.ndarray
    status: str = "ok"
    message: str = ""
    wall_time: float = 0.0
    settings: dict = field(default_factory=dict)
    info: RunInfo = field(default_factory=RunInfo)
    x: np.ndarray | None = None
    x_d: np.ndarray | None = None

    def __post_init__(self):
        for name in SERIES + TASK_SERIES:
            arr = getattr(self, name)
            if arr is not None:
                arr.setflags(write=False)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q.shape[1]

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def controller(self) -> str:
        """The controller's name (``"antsm"``...)."""
        return self.settings.get("controller", {}).get("name", "")

    def __repr__(self) -> str:
        duration = float(self.t[-1] - self.t[0]) if self.t.size else 0.0
        lines = [f"Result({self.controller or 'run'}, n={self.n}, {self.t.size} samples, "
                 f"{duration:g} s, status={self.status!r})"]
        if self.message:
            lines.append(f"  message: {self.message}")
        if self.t.size:
            rmse = np.sqrt(np.mean(self.error**2, axis=0))
            peak = np.max(np.abs(self.tau), axis=0)
            lines.append(f"  RMSE [rad]: {_repr.value(rmse)}; peak |tau| [N m]: "
                         f"{_repr.value(peak)}")
        made_for = {"case": self.info.case, "noise_variant": self.info.noise_variant,
                    "label": self.info.label,
                    "scenario": (self.info.scenario or {}).get("name")}
        made_for = {k: x for k, x in made_for.items() if x is not None}
        if made_for:
            lines.append("  for: " + ", ".join(f"{k}={x!r}" for k, x in made_for.items()))
        return "\n".join(lines)

    def to_pandas(self, wide: bool = False):
        """The time series as a :class:`pandas.DataFrame`, their units in ``df.attrs["units"]``
        (signal name -> unit, :data:`UNITS`).

        Long (default): one row per sample, joint and signal, columns ``time`` [s], ``joint``
        (1-based), ``signal`` (a name of :data:`SERIES` other than ``t``) and ``value`` (in
        the signal's unit).

        Wide (``wide=True``): one row per sample, indexed by ``time`` [s]; the columns a
        two-level :class:`pandas.MultiIndex` ``(signal, joint)``, joints 1-based, so that
        ``df["q"]`` is the joint angles (one column per joint) and ``df["tau", 2]`` joint 2's
        torque. A task-space run adds ``x`` and ``x_d``, their second level the coordinate
        (1 to 3).

        Raises:
            MissingDependency: pandas is not installed (``pip install 'tdcontrol[pandas]'``).
        """
        pd = _pandas("Result.to_pandas")
        names = SERIES[1:]
        n_t, n = self.t.size, self.n
        if wide:
            names += tuple(name for name in TASK_SERIES if getattr(self, name) is not None)
            blocks = [np.asarray(getattr(self, name)) for name in names]
            columns = pd.MultiIndex.from_tuples(
                [(name, j + 1) for name, arr in zip(names, blocks, strict=True)
                 for j in range(arr.shape[1])], names=["signal", "joint"])
            df = pd.DataFrame(np.concatenate(blocks, axis=1), columns=columns,
                              index=pd.Index(np.asarray(self.t), name="time"))
        else:
            values = np.stack([getattr(self, name) for name in names])  # (signals, N+1, n)
            df = pd.DataFrame({
                "time": np.tile(np.repeat(self.t, n), len(names)),
                "joint": np.tile(np.arange(1, n + 1), n_t * len(names)),
                "signal": pd.Categorical(np.repeat(names, n_t * n), categories=names),
                "value": values.reshape(-1),
            })
        df.attrs["units"] = {"time": "s", **{name: UNITS[name] for name in names}}
        return df

    def plot(self, **kwargs):
        """A quick look at this run: :func:`tdcontrol.plotting.result_figure`, one row per
        joint: tracking (``q`` against the reference ``q_d``), error, torque and, when the run
        has them, TDE error and ``K_hat``.

        Args:
            **kwargs: passed on to :func:`~tdcontrol.plotting.joint_overview_figure`
                (``tracking=False`` leaves out the tracking panels; ``torque_limit``,
                ``events``, ``width``...).

        Returns:
            A :class:`matplotlib.figure.Figure`.
        """
        # plotting sits above simulation in the layers, so it is looked up at call time
        # rather than imported: Result stays usable without matplotlib's import cost.
        plotting = importlib.import_module("tdcontrol.plotting")
        if self.x is None:  # a task-space run has no joint reference to draw
            kwargs.setdefault("tracking", True)
        return plotting.result_figure(self, **kwargs)

    def metrics(self, windows=None) -> dict:
        """:func:`tdcontrol.metrics.summary` of this run."""
        from ..metrics import summary

        return summary(self, windows=windows)

    def save(self, path) -> Path:
        """Write the result to ``path`` (``.npz``), atomically: a temporary file in the same
        directory, then a rename, so a crash never leaves a half-written file.

        Returns:
            The path written (``.npz`` appended when ``path`` has another suffix).

        Raises:
            ParameterTypeError: ``path`` is not a path.
            ParameterError: ``path`` is a directory, lies below a file, or cannot be written
                (no permission, disk full...); the message names it and why. Missing parent
                directories are created.
        """
        path = save_path("Result.save", path)
        meta = {"format": "tdcontrol.Result", "format_version": RESULT_FORMAT_VERSION,
                "status": self.status, "message": self.message, "wall_time": self.wall_time,
                "settings": self.settings, "info": self.info.to_dict()}
        arrays = {name: getattr(self, name) for name in SERIES}
        arrays.update({name: getattr(self, name) for name in TASK_SERIES
                       if getattr(self, name) is not None})
        # Stored, not deflated: logged floats compress badly (a 15 s run: 1.7 instead of
        # 2.4 MB) at 50 times the cost (100 ms instead of 2 ms); Result.load reads both.
        write_npz("Result.save", path, meta, arrays)
        return path

    @classmethod
    def load(cls, path) -> Result:
        """Read a result written by :meth:`save`.

        Raises:
            ResultFileError: the file is missing, truncated, not a tdcontrol result, of a
                newer format version, or holds series or metadata of the wrong type, shape or
                size (checked before the data are decompressed); the message says which.
        """
        arrays, meta = read_result_file(Path(path), SERIES, STATUSES, RESULT_FORMAT_VERSION,
                                        optional=TASK_SERIES)
        settings = meta["settings"]
        # Files written before RunInfo existed kept these fields in ``settings``.
        info = meta.get("info")
        if info is None:
            info = {k: settings.pop(k) for k in RunInfo.KEYS if k in settings}
        return cls(**arrays, status=meta["status"], message=meta["message"],
                   wall_time=meta["wall_time"], settings=settings,
                   info=RunInfo.from_dict(info))


def _pandas(owner: str):
    """The pandas module, or MissingDependency naming the extra."""
    try:
        import pandas as pd
    except ImportError:
        raise MissingDependency(
            f"{owner} needs pandas: pip install 'tdcontrol[pandas]'") from None
    return pd


def save_path(owner: str, path) -> Path:
    """The ``.npz`` path a ``save`` method writes ``path`` to, checked: a str or path, not a
    directory, not below a file (``.npz`` appended when ``path`` has another suffix)."""
    if not isinstance(path, str | os.PathLike) or isinstance(path, bytes):
        raise ParameterTypeError(f"{owner}.path must be a str or a path, got "
                                 f"{type(path).__name__}", owner=owner, name="path", value=path)
    path = Path(path)
    if path.is_dir():  # not "dir.npz" beside it
        raise ParameterError(f"{owner}.path must be a file to write, got {path}, which is a "
                             "directory", owner=owner, name="path", value=str(path))
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(
            ".npz")
    if path.is_dir():
        raise ParameterError(f"{owner}.path must be a file to write, got {path}, which is a "
                             "directory", owner=owner, name="path", value=str(path))
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ParameterError(
                    f"{owner}.path must lie in a directory, got {path}: {parent} is a file",
                    owner=owner, name="path", value=str(path))
            break
    return path


def write_npz(owner: str, path: Path, meta: dict, arrays: dict) -> None:
    """Write ``meta`` (as JSON) and ``arrays`` to ``path`` atomically: a temporary file in the
    same directory, then a rename, so a crash never leaves a half-written file."""
    try:
        with _atomic.atomic_path(path) as tmp, open(tmp, "xb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    except OSError as exc:
        raise ParameterError(f"{owner}.path: cannot write {path}: {exc.strerror or exc}",
                             owner=owner, name="path", value=str(path)) from exc
