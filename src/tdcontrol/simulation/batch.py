"""Batches of simulations: many runs of one plant and controller structure, in parallel.

The runs of a batch share the plant kind, the controller law, the trajectory and the time grid,
and differ in anything else that is a number: plant parameters (the payload mass ``m2``...),
controller gains, initial state, disturbance amplitude and phase, and the noise seed. They run
in parallel across runs (numba ``prange``, one run per thread at a time), each through the very
loop body that :func:`tdcontrol.simulate` uses, so run ``r`` of a batch gives the numbers of the
serial ``simulate`` call with the same inputs, whatever the number of threads. Batches of the
two-link arm run instead eight runs at a time in SIMD lanes (:mod:`._lanes`), with the same
numbers bit for bit by default (``lanes=``).

By default a batch keeps, per run and per joint, the metrics of :func:`tdcontrol.metrics.summary`
accumulated sample by sample inside the compiled loop, so its memory does not grow with the
length or the number of the runs; full time series are kept only for the signals asked for.

>>> import tdcontrol as tc
>>> from tdcontrol import paper
>>> arms = [paper.arm(m2=m) for m in (0.8, 1.0, 1.2)]
>>> batch = tc.simulate_batch(arms, paper.controller("antsm"), paper.trajectory(1),
...                           duration=15.0, disturbance=tc.SineDisturbance(1.0, 0.5))
>>> batch.rmse.shape                        # (n_runs, n)
(3, 2)
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange

from .. import _repr
from .. import _validate as v
from ..controllers.base import Controller
from ..errors import ParameterError, ParameterTypeError, ShapeError
from ..metrics import _windows
from ..plants.base import Plant
from ..signals import Disturbance, MeasurementNoise
from ..trajectories import Trajectory
from . import _lanes, _loop
from .closed_loop import (
    DEFAULT_BOUNDS,
    VELOCITY_SOURCES,
    Result,
    check_delay,
    velocity_mode,
)
from .status import divergence_message

__all__ = ["simulate_batch", "BatchResult", "SERIES", "METRICS"]

#: Per-run metrics of a batch, the keys of :func:`tdcontrol.metrics.summary` (each (n_runs, n)).
METRICS = _loop.METRICS
#: Signals a batch can keep in full (``series=``), each (n_runs, N+1, n).
SERIES = ("q", "dq", "tau", "h", "h_hat", "K_hat", "s", "error")
_LOG_ROWS = {"q": _loop.LOG_Q, "dq": _loop.LOG_DQ, "tau": _loop.LOG_TAU, "h": _loop.LOG_H,
             "h_hat": _loop.LOG_H_HAT, "K_hat": _loop.LOG_K_HAT, "s": _loop.LOG_S}
# Noise of a block of runs is drawn before the block runs; this bounds its memory [bytes].
_NOISE_BLOCK_BYTES = 64 * 2**20


@njit(cache=True, parallel=True)
def _batch_kernel(kind, p_all, q0_all, dq0_all, icfg, fcfg_all, gains_all, M_bar_all,
                  n_state_rows, model_kind, model_p_all, ref, dt, substeps, d_amp_all,
                  d_omega_all, d_phase_all, d_step_t_all, d_step_v_all, d_table, noise_all,
                  vel_mode, bounds, wbounds, keep_rows, series_out, metrics_out, wmetrics_out,
                  status_out, value_out, n_done_out, meas_delay, act_delay):
    """Run ``p_all.shape[0]`` simulations in parallel, one :func:`_loop.simulate_run` each.

    Per-run inputs have the run as their first axis (``noise_all`` shape (R, N+1, n), or
    (R, 0, n) for none); ``keep_rows`` lists the log rows copied into ``series_out``
    (R, K, N+1, n). Outputs: ``metrics_out`` (R, N_METRICS, n), ``wmetrics_out`` (R, W, n),
    ``status_out`` (R, 3), ``value_out`` (R,), ``n_done_out`` (R,).
    """
    n_runs = p_all.shape[0]
    n = q0_all.shape[1]
    n_samples = ref.shape[0]
    n_keep = keep_rows.shape[0]
    n_log = n_samples if n_keep > 0 else 0
    n_win = wbounds.shape[0]
    for r in prange(n_runs):
        state = np.zeros((n_state_rows, n))
        log = np.empty((_loop.N_LOG, n_log, n))
        macc = np.empty((_loop.N_ACC, n))
        wacc = np.empty((n_win, 2, n))
        status = np.empty(3, dtype=np.int64)
        value = np.empty(1)
        n_done = _loop.simulate_run(
            kind, p_all[r], q0_all[r], dq0_all[r], icfg, fcfg_all[r], gains_all[r],
            M_bar_all[r], state, model_kind, model_p_all[r], ref, dt, substeps, d_amp_all[r],
            d_omega_all[r], d_phase_all[r], d_step_t_all[r], d_step_v_all[r], d_table,
            noise_all[r], vel_mode, bounds, log, status, value, wbounds, macc, wacc, False,
            meas_delay, act_delay)
        _loop.finish_metrics(macc, wacc, n_done, dt, metrics_out[r], wmetrics_out[r])
        for c in range(n_keep):
            row = keep_rows[c]
            for k in range(n_done):
                for i in range(n):
                    series_out[r, c, k, i] = log[row, k, i]
        for j in range(3):
            status_out[r, j] = status[j]
        value_out[r] = value[0]
        n_done_out[r] = n_done


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Per-run metrics (and, when asked, time series) of a batch; a table with one row per run.

    Every metric is an array of shape (n_runs, n), per run and per joint, over the samples the
    run kept (a diverged run keeps those up to the one where it stopped), as
    :func:`tdcontrol.metrics.summary` computes it from the run's :class:`~tdcontrol.Result`
    (sums in sample order, so the numbers agree to rounding). Undefined values are NaN
    (``rmse_after_1s`` of a run shorter than 1 s, ``tde_error_rms`` without TDE, ``K_hat_*``
    without adaptation).

    Columns are attributes and items alike: ``batch.rmse is batch["rmse"]``; the per-run
    parameters recorded in :attr:`params` (``batch["m2"]``, ``batch["seed"]``) too.

    Attributes:
        t: sample times [s], shape (N+1,).
        reference: the shared reference, rows ``q_d, dq_d, ddq_d``, shape (N+1, 3, n).
        rmse, rmse_after_1s, max_abs_error: the metrics, each (n_runs, n), in [rad]; so
            are iae [rad s], ise [rad^2 s], itae [rad s^2], rms_torque, tau_total_variation,
            tde_error_rms [N m], K_hat_mean and K_hat_max [rad/s^2].
        windows: ``{label: RMSE per run and joint (n_runs, n)}`` of the requested windows.
        status: ``"ok"`` or ``"diverged"`` per run, shape (n_runs,).
        message: what happened to each run (``""`` when it completed).
        n_samples: samples each run kept, shape (n_runs,).
        params: per-run inputs worth a column (``"seed"``, and what the caller adds).
        series: ``{name: (n_runs, N+1, n)}`` for the names in ``series=``; NaN after a diverged
            run stopped.
        wall_time: seconds the batch took; settings: what made it (JSON-able).
    """

    t: np.ndarray
    reference: np.ndarray
    rmse: np.ndarray
    rmse_after_1s: np.ndarray
    max_abs_error: np.ndarray
    iae: np.ndarray
    ise: np.ndarray
    itae: np.ndarray
    rms_torque: np.ndarray
    tau_total_variation: np.ndarray
    tde_error_rms: np.ndarray
    K_hat_mean: np.ndarray
    K_hat_max: np.ndarray
    windows: dict
    status: np.ndarray
    message: tuple
    n_samples: np.ndarray
    params: dict = field(default_factory=dict)
    series: dict = field(default_factory=dict)
    wall_time: float = 0.0
    settings: dict = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        """Number of runs."""
        return self.status.shape[0]

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.rmse.shape[1]

    @property
    def ok(self) -> np.ndarray:
        """Whether each run completed, shape (n_runs,)."""
        return self.status == "ok"

    def __repr__(self) -> str:
        n_ok = int(np.count_nonzero(self.ok))
        lines = [f"BatchResult({self.n_runs} runs x {self.n} joints, {self.t.size} samples, "
                 f"{n_ok} ok, {self.n_runs - n_ok} diverged, {self.wall_time:.3g} s)"]
        if n_ok:
            rmse = self.rmse[self.ok]
            lines.append(f"  RMSE [rad] per joint: median {_repr.value(np.median(rmse, 0))}, "
                         f"max {_repr.value(np.max(rmse, 0))}")
        lines.append(f"  columns: {', '.join(self.keys())}")
        if self.series:
            lines.append(f"  series: {', '.join(self.series)}")
        return "\n".join(lines)

    def keys(self) -> list:
        """The column names: the metrics, ``status``, ``n_samples``, ``message`` and
        :attr:`params`."""
        return [*METRICS, "status", "n_samples", "message", *self.params]

    def __getitem__(self, key):
        if key in METRICS or key in ("status", "n_samples", "message"):
            return getattr(self, key)
        if key in self.params:
            return self.params[key]
        raise KeyError(f"BatchResult has no column {key!r}; columns: {', '.join(self.keys())}")

    def __contains__(self, key) -> bool:
        return key in self.keys()

    def __len__(self) -> int:
        return self.n_runs

    def table(self) -> dict:
        """Flat columns of equal length n_runs (``rmse_j1``, ``rmse_j2``, ..., the window
        RMSEs as ``rmse_<label>_j1``, the parameters, ``status``), ready for
        ``pandas.DataFrame(batch.table())`` or a CSV writer."""
        out = {}
        for name in self.params:
            col = np.asarray(self.params[name])
            if col.ndim == 1:
                out[name] = col
            else:
                for j in range(col.shape[1]):
                    out[f"{name}_j{j + 1}"] = col[:, j]
        for name in METRICS:
            values = getattr(self, name)
            for j in range(self.n):
                out[f"{name}_j{j + 1}"] = values[:, j]
        for label, values in self.windows.items():
            for j in range(self.n):
                out[f"rmse_{label}_j{j + 1}"] = values[:, j]
        out["status"] = self.status
        out["n_samples"] = self.n_samples
        return out

    def result(self, r: int) -> Result:
        """Run ``r`` as a :class:`~tdcontrol.Result` (needs ``series="all"``)."""
        r = v.check_int("BatchResult.result", "r", r, lo=0, hi=self.n_runs - 1)
        missing = [name for name in SERIES if name not in self.series]
        if missing:
            raise ParameterError(
                f"BatchResult.result needs every series; this batch kept "
                f"{sorted(self.series) or 'none'}: run it with series='all'",
                owner="BatchResult", name="series")
        keep = slice(0, int(self.n_samples[r]))
        ref = self.reference
        s = {name: np.array(self.series[name][r, keep]) for name in SERIES}
        settings = {**self.settings, "batch_run": r}
        return Result(t=self.t[keep].copy(), q=s["q"], dq=s["dq"], q_d=ref[keep, 0].copy(),
                      dq_d=ref[keep, 1].copy(), error=s["error"], tau=s["tau"], h=s["h"],
                      h_hat=s["h_hat"], K_hat=s["K_hat"], s=s["s"], status=str(self.status[r]),
                      message=self.message[r], wall_time=0.0, settings=settings)


def _as_runs(own: str, name: str, value, cls, n_runs_hint):
    """A single object or a sequence of objects of ``cls``; returns the list (length 1 for a
    single object)."""
    if isinstance(value, cls):
        return [value]
    if isinstance(value, Sequence) and not isinstance(value, str | bytes) and len(value) > 0:
        for i, item in enumerate(value):
            if not isinstance(item, cls):
                raise ParameterTypeError(
                    f"{own}.{name}[{i}] must be a {cls.__name__}, got {type(item).__name__}",
                    owner=own, name=name, value=item)
        return list(value)
    raise ParameterTypeError(
        f"{own}.{name} must be a {cls.__name__} or a non-empty sequence of them, "
        f"got {type(value).__name__}", owner=own, name=name, value=value)


def _n_runs(own: str, lengths: dict) -> int:
    """The common number of runs of the per-run arguments (length 1 broadcasts)."""
    sizes = {name: size for name, size in lengths.items() if size != 1}
    if len(set(sizes.values())) > 1:
        listed = ", ".join(f"{name} has {size}" for name, size in sizes.items())
        raise ParameterError(f"{own}: per-run arguments must have the same number of runs; "
                             f"{listed}", owner=own, name=next(iter(sizes)))
    return next(iter(sizes.values()), 1)


def _pick(items: list, r: int):
    return items[0] if len(items) == 1 else items[r]


def _stack_kernels(own: str, plants: list, n: int, n_runs: int):
    kinds, params = [], []
    for i, plant in enumerate(plants):
        kernel = plant.kernel()
        if kernel is None:
            raise ParameterError(
                f"{own}.plant[{i}]: {type(plant).__name__} steps in its own engine and has no "
                "compiled kernel; a batch runs analytic plants only (call simulate() per run "
                "for engine plants)", owner=own, name="plant", value=plant)
        if plant.n != n:
            raise ShapeError(f"{own}: plant[{i}] has n = {plant.n} joints, the controller {n}",
                             owner=own, name="plant", value=plant.n)
        kinds.append(kernel[0])
        params.append(np.asarray(kernel[1], dtype=float))
    if len(set(kinds)) > 1 or len({p.shape for p in params}) > 1:
        raise ParameterError(f"{own}.plant: every run needs the same kind of plant, got "
                             f"{sorted({type(p).__name__ for p in plants})}", owner=own,
                             name="plant")
    p_all = np.ascontiguousarray(np.stack([_pick(params, r) for r in range(n_runs)]))
    return kinds[0], p_all


def _stack_controllers(own: str, controllers: list, n_runs: int):
    first = controllers[0]
    for i, ctrl in enumerate(controllers):
        same = (type(ctrl) is type(first) and ctrl.n == first.n
                and np.array_equal(ctrl.icfg, first.icfg)
                and ctrl.state.shape == first.state.shape
                and math.isclose(ctrl.dt, first.dt, rel_tol=1e-12))
        if not same:
            raise ParameterError(
                f"{own}.controller[{i}] differs from controller[0] in structure (class, n, dt, "
                "delay, switching or bad-measurement policy); a batch varies gains only",
                owner=own, name="controller", value=ctrl)
    pick = [_pick(controllers, r) for r in range(n_runs)]
    fcfg = np.ascontiguousarray(np.stack([c.fcfg for c in pick]))
    gains = np.ascontiguousarray(np.stack([c.gains for c in pick]))
    M_bar = np.ascontiguousarray(np.stack([c.M_bar for c in pick]))
    model_kind, model_p = 0, np.zeros((n_runs, 1))
    if first.model_based:
        kinds, ps = [], []
        for ctrl in pick:
            model = ctrl.model
            if not ctrl.include_friction and hasattr(model, "without_friction"):
                model = model.without_friction()
            mk = model.kernel() if hasattr(model, "kernel") else None
            if mk is None:
                raise ParameterError(f"{own}: ComputedTorque.model must have a compiled kernel "
                                     "to run in a batch", owner=own, name="controller")
            kinds.append(mk[0])
            ps.append(np.asarray(mk[1], dtype=float))
        if len(set(kinds)) > 1 or len({p.shape for p in ps}) > 1:
            raise ParameterError(f"{own}: every ComputedTorque.model must be of the same kind",
                                 owner=own, name="controller")
        model_kind, model_p = kinds[0], np.ascontiguousarray(np.stack(ps))
    icfg = np.array(first.icfg, dtype=np.int64)
    return icfg, fcfg, gains, M_bar, first.state.shape[0], model_kind, model_p


def _stack_disturbances(own: str, disturbance, n: int, n_runs: int, make_stage_times):
    """Per-run disturbance arrays; ``make_stage_times()`` builds the stage-time grid, which only
    callable disturbances need."""
    zeros = np.zeros((0, n))

    def spec_of(d):
        return d.kernel_spec(n, make_stage_times() if d.needs_stage_grid else np.zeros(0))

    if disturbance is None:
        specs, shared = [None], True
    elif isinstance(disturbance, Disturbance):
        specs, shared = [spec_of(disturbance)], True
    else:
        items = _as_runs(own, "disturbance", disturbance, Disturbance, n_runs)
        specs, shared = [spec_of(d) for d in items], len(items) == 1
    if specs[0] is None:
        empty = (np.zeros((n_runs, 0, n)),) * 3
        return (*empty, np.zeros((n_runs, 0)), np.zeros((n_runs, 0, n)), zeros)
    first = specs[0]
    for i, spec in enumerate(specs):
        if not shared and spec.table.shape[0] > 0:
            raise ParameterError(
                f"{own}.disturbance[{i}] has a CallableDisturbance part; per-run disturbances "
                "must be sines and steps (a callable may be shared by all runs)",
                owner=own, name="disturbance")
        if (spec.amp.shape != first.amp.shape
                or spec.step_time.shape != first.step_time.shape):
            raise ParameterError(
                f"{own}.disturbance[{i}] has {spec.amp.shape[0]} sine and "
                f"{spec.step_time.shape[0]} step terms, disturbance[0] has "
                f"{first.amp.shape[0]} and {first.step_time.shape[0]}; every run needs the "
                "same structure", owner=own, name="disturbance")
    pick = [_pick(specs, r) for r in range(n_runs)]

    def stack(attr):
        return np.ascontiguousarray(np.stack([getattr(s, attr) for s in pick]), dtype=float)

    table = np.ascontiguousarray(first.table, dtype=float) if shared else zeros
    return (stack("amp"), stack("omega"), stack("phase"), stack("step_time"),
            stack("step_value"), table)


def _per_run_array(own: str, name: str, value, n: int, n_runs: int, default) -> np.ndarray:
    if value is None:
        return np.ascontiguousarray(np.broadcast_to(default, (n_runs, n)), dtype=float)
    arr = v.check_array(own, name, value, (None,) * np.ndim(value))
    if arr.shape == (n,):
        return np.ascontiguousarray(np.broadcast_to(arr, (n_runs, n)))
    if arr.shape == (n_runs, n):
        return np.ascontiguousarray(arr)
    raise ShapeError(f"{own}.{name}: expected shape ({n},) or ({n_runs}, {n}), got shape "
                     f"{arr.shape}", owner=own, name=name, value=value)


def _seeds(own: str, seed, n_runs: int) -> list:
    if seed is None or isinstance(seed, int | np.integer) and not isinstance(seed, bool):
        seeds = [seed] * n_runs
    elif isinstance(seed, Sequence | np.ndarray) and not isinstance(seed, str | bytes):
        seeds = list(seed)
        if len(seeds) == 1:  # broadcasts like every per-run argument of length 1
            seeds = seeds * n_runs
    else:
        raise ParameterTypeError(f"{own}.seed must be an integer, None or a sequence of them, "
                                 f"got {v.fmt(seed)}", owner=own, name="seed", value=seed)
    return [None if s is None else v.check_int(own, "seed", s, lo=0) for s in seeds]


def _series_names(own: str, series) -> tuple:
    if series is None:
        return ()
    if isinstance(series, str):
        if series == "all":
            return SERIES
        series = (series,)
    names = tuple(v.check_choice(own, "series", name, SERIES) for name in series)
    return tuple(dict.fromkeys(names))


def _window_bounds(own: str, windows, t: np.ndarray):
    labels = _windows(own, windows)
    bounds = np.zeros((len(labels), 2))
    pairs = {}
    for w, (label, pair) in enumerate(labels.items()):
        arr = v.check_array(own, f"windows[{label!r}]", pair, (2,))
        t0, t1 = float(arr[0]), float(arr[1])
        if not t0 < t1:
            raise ParameterError(f"{own}.windows[{label!r}] must be (t0, t1) with t0 < t1, got "
                                 f"{v.fmt(arr)}", owner=own, name="windows", value=pair)
        # The slack of metrics.summary: boundaries on the grid count despite k dt rounding.
        slack = 1e-9 * max(1.0, abs(t0), abs(t1))
        bounds[w] = (t0 - slack, t1 + slack)
        pairs[label] = [t0, t1]
        if not np.any((t >= bounds[w, 0]) & (t <= bounds[w, 1])):
            raise ParameterError(
                f"{own}.windows[{label!r}] must select at least one sample of the run "
                f"(t from {t[0]:g} to {t[-1]:g} s), got {v.fmt(arr)}", owner=own,
                name="windows", value=pair)
    return list(labels), bounds, pairs


@contextmanager
def _threads(own: str, threads):
    """Run with ``threads`` numba threads (None: numba's current setting), restored after."""
    if threads is None:
        yield numba.get_num_threads()
        return
    threads = v.check_int(own, "threads", threads, lo=1, hi=numba.config.NUMBA_NUM_THREADS)
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        yield threads
    finally:
        numba.set_num_threads(before)


def simulate_batch(plant, controller, trajectory: Trajectory, *, duration: float,
                   dt: float | None = None, substeps: int = 10, q0=None, dq0=None,
                   disturbance=None, noise: MeasurementNoise | None = None, seed=0,
                   velocity: str = "difference", bounds: dict | None = None, windows=None,
                   series=None, threads: int | None = None, measurement_delay: int = 0,
                   actuation_delay: int = 0, lanes: bool | str | None = None) -> BatchResult:
    """Run many simulations of one plant and controller structure in parallel.

    Each run is what :func:`tdcontrol.simulate` would compute for its own inputs, bit for bit,
    whatever the number of threads: per-run randomness comes from per-run seeds only.

    Plants without a built-in compiled kernel (a :class:`~tdcontrol.Plant` written in Python,
    a ``NumbaPlant``, MuJoCo plants) run one after the other through
    :func:`~tdcontrol.simulate`, with the metrics of :func:`tdcontrol.metrics.summary` per run:
    the same result, not in parallel.

    Args:
        plant: a :class:`~tdcontrol.Plant`, or a sequence of them, one per run (with a compiled
            kernel: same kind, parameters free).
        controller: a :class:`~tdcontrol.Controller`, or a sequence, one per run (same class,
            ``n``, ``dt``, delay, switching and bad-measurement policy; gains free).
        trajectory: the reference, shared by every run.
        duration, dt, substeps, velocity, bounds: as for :func:`~tdcontrol.simulate`.
        q0, dq0: initial state [rad], [rad/s]: shape (n,) for every run or (n_runs, n);
            default ``q_d(0)`` and zero.
        disturbance: None, a :class:`~tdcontrol.signals.Disturbance` shared by every run, or a
            sequence of them, one per run, of the same structure (the same number of sine and
            step terms; a ``CallableDisturbance`` only shared).
        noise: a :class:`~tdcontrol.MeasurementNoise` shared by every run, or None.
        seed: the seed of each run's noise generator (``numpy.random.default_rng(seed)``, as
            ``simulate``): one integer for every run (the same noise in each run: common random
            numbers) or a sequence of n_runs integers.
        windows: extra RMSE windows, as for :func:`tdcontrol.metrics.summary`.
        series: names from :data:`SERIES` to keep in full, ``"all"``, or None (metrics only).
        threads: numba threads to use (default: numba's current setting, all cores unless
            changed); the setting is restored afterwards.
        measurement_delay, actuation_delay: [samples], shared by every run, as for
            :func:`~tdcontrol.simulate`.
        lanes: how a batch of the two-link arm with a TDC-family law (no wrapped joints, at
            most one disturbance sine, no delays, no series) runs: in SIMD lanes, eight runs per
            instruction stream. ``None`` (default): in lanes with the C library's trigonometry
            (the serial numbers, bit for bit) when the batch qualifies and has at least eight
            runs, else run by run. ``"exact"`` (or True): in those lanes, ParameterError naming
            what prevents it. ``"fast"``: in lanes with sine and cosine in packed arithmetic
            (:mod:`tdcontrol.simulation._vecmath`, within one unit in the last place of the C
            library's), about 1.5x faster than the exact lanes; not bit for bit: the metrics
            differ from the serial run's in the last digits, and over long runs a last-bit
            difference that flips the adaptive law's ``sgn(|s| - Delta)`` sends a run on its
            own path (``benchmarks/RESULTS.md``). False: run by run through the serial loop.

    Returns:
        A :class:`BatchResult`. A run that diverges is reported in its ``status`` and
        ``message``; the other runs complete.

    The number of runs is the length of the per-run sequences (``plant``, ``controller``,
    ``disturbance``, ``seed``, ``q0``, ``dq0``), which must agree; a single object or value is
    shared by every run.
    """
    own = "simulate_batch"
    plants = _as_runs(own, "plant", plant, Plant, None)
    controllers = _as_runs(own, "controller", controller, Controller, None)
    if not controllers[0].has_kernel:
        raise ParameterError(
            f"{own}.controller: {type(controllers[0]).__name__} has no compiled kernel (a "
            "task-space controller); run it with simulate()", owner=own, name="controller")
    if not isinstance(trajectory, Trajectory):
        raise ParameterTypeError(f"{own}.trajectory must be a Trajectory, got "
                                 f"{type(trajectory).__name__}", owner=own, name="trajectory",
                                 value=trajectory)
    if noise is not None and not isinstance(noise, MeasurementNoise):
        raise ParameterTypeError(f"{own}.noise must be a MeasurementNoise or None, got "
                                 f"{type(noise).__name__}", owner=own, name="noise", value=noise)
    lengths = {"plant": len(plants), "controller": len(controllers)}
    if disturbance is not None and not isinstance(disturbance, Disturbance):
        lengths["disturbance"] = len(_as_runs(own, "disturbance", disturbance, Disturbance,
                                              None))
    if isinstance(seed, Sequence | np.ndarray) and not isinstance(seed, str | bytes):
        lengths["seed"] = len(seed)
    for name, value in (("q0", q0), ("dq0", dq0)):
        if value is not None and np.ndim(value) == 2:
            lengths[name] = np.shape(value)[0]
    n_runs = _n_runs(own, lengths)

    first = controllers[0]
    n = first.n
    if trajectory.n != n:
        raise ShapeError(f"{own}: trajectory has n = {trajectory.n} joints, the controller {n}",
                         owner=own, name="trajectory", value=trajectory.n)
    if dt is None:
        dt = first.dt
    dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
    if not math.isclose(dt, first.dt, rel_tol=1e-12):
        raise ParameterError(
            f"{own}.dt must equal the controller's dt = {v.fmt(first.dt)} s, got {v.fmt(dt)}",
            owner=own, name="dt", value=dt)
    steps = v.check_sample_count(own, duration, dt)
    duration = v.check_number(own, "duration", duration)
    if not trajectory.covers(duration):
        raise ParameterError(
            f"{own}.trajectory ends at t = {v.fmt(trajectory.duration)} s, shorter than "
            f"duration = {v.fmt(duration)} s", owner=own, name="trajectory", value=duration)
    substeps = v.check_substeps(own, substeps)
    velocity = v.check_choice(own, "velocity", velocity, VELOCITY_SOURCES)
    bnd = dict(DEFAULT_BOUNDS)
    if bounds is not None:
        v.check_no_unknown(own, bounds, DEFAULT_BOUNDS, what="bound")
        for key, value in bounds.items():
            bnd[key] = v.check_number(own, key, value, lo=0.0, lo_open=True)
    seeds = _seeds(own, seed, n_runs)
    keep = _series_names(own, series)
    measurement_delay = check_delay(own, "measurement_delay", measurement_delay)
    actuation_delay = check_delay(own, "actuation_delay", actuation_delay)
    lanes = _lane_mode(own, lanes)

    stages = 2 * steps * substeps + 1 if disturbance is not None else 0
    v.check_memory(own, "duration", duration,
                   8.0 * ((steps + 1) * (n * (n_runs * (len(keep) + 1) + 7) + 1)
                          + stages * (n + 1)),
                   f"{n_runs} runs x {steps + 1} samples x {n} joints, {stages} disturbance "
                   "stages", "shorten duration, raise dt, keep fewer series or split the runs")
    t = np.arange(steps + 1) * dt
    q_d, dq_d, ddq_d = trajectory.sample(t)
    ref = np.ascontiguousarray(np.stack([q_d, dq_d, ddq_d], axis=1))
    labels, wbounds, window_pairs = _window_bounds(own, windows, t)
    # Plants that step themselves, or bring their own fused loop (NumbaPlant), run one by one.
    if any(plant.kernel() is None or hasattr(plant, "run_loop") for plant in plants):
        if lanes:
            raise ParameterError(f"{own}.lanes={lanes!r}: the lanes run the two-link arm's "
                                 f"compiled kernel, not {type(plants[0]).__name__}", owner=own,
                                 name="lanes", value=lanes)
        return _simulate_each(plants, controllers, trajectory, n_runs, t, ref, duration=duration,
                              dt=dt, substeps=substeps, q0=_per_run_array(own, "q0", q0, n,
                                                                          n_runs, q_d[0]),
                              dq0=_per_run_array(own, "dq0", dq0, n, n_runs, np.zeros(n)),
                              disturbance=disturbance, noise=noise, seeds=seeds,
                              velocity=velocity, bounds=bnd, windows=window_pairs, keep=keep)
    kind, p_all = _stack_kernels(own, plants, n, n_runs)
    icfg, fcfg, gains, M_bar, n_rows, model_kind, model_p = _stack_controllers(
        own, controllers, n_runs)
    d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table = _stack_disturbances(
        own, disturbance, n, n_runs,
        lambda: np.arange(2 * steps * substeps + 1) * (dt / substeps / 2.0))
    q0_all = _per_run_array(own, "q0", q0, n, n_runs, q_d[0])
    dq0_all = _per_run_array(own, "dq0", dq0, n, n_runs, np.zeros(n))
    vel_mode = velocity_mode(velocity, noise)
    bounds_arr = np.array([bnd["q_max"], bnd["dq_max"], bnd["tau_max"]])

    # "error" is q_d - q, computed from q afterwards.
    log_names = [name for name in keep if name != "error"]
    if "error" in keep and "q" not in log_names:
        log_names.append("q")
    keep_rows = np.array([_LOG_ROWS[name] for name in log_names], dtype=np.int64)
    n_samples = steps + 1
    why_not = _lanes.qualifies(kind, n, icfg, gains, d_amp, d_step_t, d_table,
                               measurement_delay, actuation_delay, len(log_names))
    if lanes and why_not:
        raise ParameterError(f"{own}.lanes={lanes!r}: {why_not}", owner=own, name="lanes",
                             value=lanes)
    use_lanes = not why_not and (lanes is not None or n_runs >= _lanes.LANES) and lanes != ""
    series_out = np.full((n_runs, len(log_names), n_samples if log_names else 0, n), np.nan)
    metrics_out = np.empty((n_runs, _loop.N_METRICS, n))
    wmetrics_out = np.empty((n_runs, len(labels), n))
    status_out = np.empty((n_runs, 3), dtype=np.int64)
    value_out = np.empty(n_runs)
    n_done_out = np.empty(n_runs, dtype=np.int64)

    # Read-only like a controller's and a plant's own arrays: then the batch calls the loop
    # with the argument types of simulate(), and one compiled (and cached) loop serves both.
    for arr in (p_all, icfg, fcfg, gains, M_bar):
        arr.setflags(write=False)
    start = time.perf_counter()
    with _threads(own, threads) as n_threads, numba.parallel_chunksize(1):
        if noise is None:
            blocks = [(0, n_runs)]
        else:
            per_run = n_samples * n * 8
            size = max(n_threads, min(4 * n_threads, _NOISE_BLOCK_BYTES // per_run))
            if use_lanes:  # whole blocks of lanes for every thread
                unit = _lanes.LANES * n_threads
                size = unit * max(1, _NOISE_BLOCK_BYTES // per_run // unit)
            blocks = [(lo, min(lo + size, n_runs)) for lo in range(0, n_runs, size)]
        for lo, hi in blocks:
            if noise is None:
                noise_block = np.zeros((hi - lo, 0, n))
            else:
                # Each run's noise from its own generator, exactly as simulate() draws it.
                noise_block = np.empty((hi - lo, n_samples, n))
                for j in range(hi - lo):
                    noise_block[j] = noise.sample(np.random.default_rng(seeds[lo + j]),
                                                  n_samples, n)
            sl = slice(lo, hi)
            if use_lanes:
                _lanes.lanes_kernel(_lanes.LANES, lanes == "fast", icfg, p_all[sl],
                                    q0_all[sl], dq0_all[sl], fcfg[sl], gains[sl], M_bar[sl],
                                    ref, dt, substeps, d_amp[sl], d_omega[sl], d_phase[sl],
                                    noise_block, vel_mode, bounds_arr, wbounds,
                                    metrics_out[sl], wmetrics_out[sl], status_out[sl],
                                    value_out[sl], n_done_out[sl])
                continue
            _batch_kernel(kind, p_all[sl], q0_all[sl], dq0_all[sl], icfg, fcfg[sl], gains[sl],
                          M_bar[sl], n_rows, model_kind, model_p[sl], ref, dt, substeps,
                          d_amp[sl], d_omega[sl], d_phase[sl], d_step_t[sl], d_step_v[sl],
                          d_table, noise_block, vel_mode, bounds_arr, wbounds, keep_rows,
                          series_out[sl], metrics_out[sl], wmetrics_out[sl], status_out[sl],
                          value_out[sl], n_done_out[sl], measurement_delay, actuation_delay)
    wall = time.perf_counter() - start

    status = np.where(status_out[:, 0] == _loop.OK, "ok", "diverged")
    message = tuple(
        "" if status_out[r, 0] == _loop.OK else divergence_message(
            int(status_out[r, 0]), int(status_out[r, 1]), int(status_out[r, 2]),
            float(value_out[r]), int(n_done_out[r]), t)
        for r in range(n_runs))
    kept = {}
    for c, name in enumerate(log_names):
        kept[name] = series_out[:, c]
    if "error" in keep:
        kept["error"] = ref[None, :, 0, :] - kept["q"]
        if "q" not in keep:
            del kept["q"]
    for arr in kept.values():
        arr.setflags(write=False)
    metrics = {name: metrics_out[:, m, :].copy() for m, name in enumerate(METRICS)}
    settings = {
        "n_runs": n_runs, "plant": type(plants[0]).__name__, "controller": first.name,
        "trajectory": trajectory.to_dict(), "duration": duration, "dt": dt,
        "substeps": substeps, "noise": None if noise is None else noise.to_dict(),
        "velocity": velocity, "bounds": bnd, "windows": window_pairs,
        "series": list(keep), "threads": n_threads, "integrator": "rk4",
        "measurement_delay": measurement_delay, "actuation_delay": actuation_delay,
        "lanes": (lanes or "exact") if use_lanes else None,
    }
    ref.setflags(write=False)
    return BatchResult(
        t=t, reference=ref, **metrics,
        windows={label: wmetrics_out[:, w, :].copy() for w, label in enumerate(labels)},
        status=status, message=message, n_samples=n_done_out,
        params={"seed": np.array([-1 if s is None else s for s in seeds], dtype=np.int64)},
        series=kept, wall_time=wall, settings=settings)


def _lane_mode(own: str, lanes) -> str | None:
    """``lanes=`` as ``None`` (automatic), ``"exact"``, ``"fast"`` or ``""`` (off)."""
    if lanes is None:
        return None
    if isinstance(lanes, bool | np.bool_):
        return "exact" if lanes else ""
    if isinstance(lanes, str) and lanes in ("exact", "fast"):
        return lanes
    raise ParameterError(f"{own}.lanes must be None, True, False, 'exact' or 'fast', got "
                         f"{v.fmt(lanes)}", owner=own, name="lanes", value=lanes)


def _simulate_each(plants, controllers, trajectory, n_runs, t, ref, *, duration, dt, substeps,
                   q0, dq0, disturbance, noise, seeds, velocity, bounds, windows,
                   keep) -> BatchResult:
    """A batch of plants that step themselves: each run through ``simulate``, one by one."""
    from ..metrics import summary
    from .closed_loop import simulate

    dists = ([None] if disturbance is None else
             [disturbance] if isinstance(disturbance, Disturbance) else list(disturbance))
    n = ref.shape[2]
    n_samples = t.shape[0]
    metrics = {name: np.full((n_runs, n), np.nan) for name in METRICS}
    wmetrics = {label: np.full((n_runs, n), np.nan) for label in windows}
    kept = {name: np.full((n_runs, n_samples, n), np.nan) for name in keep}
    status, message, n_done = [], [], np.empty(n_runs, dtype=np.int64)
    start = time.perf_counter()
    for r in range(n_runs):
        res = simulate(_pick(plants, r), _pick(controllers, r), trajectory, duration=duration,
                       dt=dt, substeps=substeps, q0=q0[r], dq0=dq0[r],
                       disturbance=_pick(dists, r), noise=noise, seed=seeds[r],
                       velocity=velocity, bounds=bounds)
        doc = summary(res, windows={k: tuple(pair) for k, pair in windows.items()
                                    if np.any(res.t >= pair[0] - 1e-9 * max(1.0, pair[0]))})
        for name in METRICS:
            metrics[name][r] = [np.nan if x is None else x for x in doc[name]]
        for label, values in doc["windows"].items():
            wmetrics[label][r] = [np.nan if x is None else x for x in values]
        for name in keep:
            series = getattr(res, name)
            kept[name][r, :series.shape[0]] = series
        status.append(res.status)
        message.append(res.message)
        n_done[r] = res.t.shape[0]
    wall = time.perf_counter() - start
    for arr in kept.values():
        arr.setflags(write=False)
    settings = {
        "n_runs": n_runs, "plant": type(plants[0]).__name__, "controller": controllers[0].name,
        "trajectory": trajectory.to_dict(), "duration": duration, "dt": dt,
        "substeps": substeps, "noise": None if noise is None else noise.to_dict(),
        "velocity": velocity, "bounds": bounds, "windows": windows, "series": list(keep),
        "threads": 1, "integrator": "rk4",
    }
    ref.setflags(write=False)
    return BatchResult(
        t=t, reference=ref, **metrics, windows=wmetrics, status=np.array(status),
        message=tuple(message), n_samples=n_done,
        params={"seed": np.array([-1 if s is None else s for s in seeds], dtype=np.int64)},
        series=kept, wall_time=wall, settings=settings)
