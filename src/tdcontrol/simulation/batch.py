"""Batches of simulations: many runs of one plant and controller structure, in parallel.

The runs of a batch share the plant kind, the controller law, the trajectory and the time grid,
and differ in anything else that is a number: plant parameters (the payload mass ``m2``...),
controller gains, initial state, disturbance amplitude and phase, and the noise seed. They run
in parallel across runs (numba ``prange``, one run per thread at a time), each through the very
loop body that :func:`tdcontrol.simulate` uses, so run ``r`` of a batch gives the numbers of the
serial ``simulate`` call with the same inputs, whatever the number of threads. Batches of the
two-link arm run instead sixteen runs at a time in SIMD lanes (:mod:`._lanes`), with the same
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

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from .. import _repr
from .. import _validate as v
from ..errors import ParameterError
from ..signals import Disturbance, MeasurementNoise
from ..trajectories import Trajectory
from . import _compile_notice, _lanes, _loop
from ._batch_columns import varied_inputs
from ._batch_prepare import SERIES, BatchPlan, _pick, prepare_batch
from ._result_file import read_batch_file
from .result import STATUSES, Result, _pandas, save_path, write_npz
from .status import divergence_message

__all__ = ["simulate_batch", "BatchResult", "SERIES", "METRICS", "BATCH_FORMAT_VERSION"]

BATCH_FORMAT_VERSION = 1
#: The unit of each metric (``df.attrs["units"]`` of :meth:`BatchResult.to_pandas`).
METRIC_UNITS = {"rmse": "rad", "rmse_after_1s": "rad", "max_abs_error": "rad", "iae": "rad s",
                "ise": "rad^2 s", "itae": "rad s^2", "rms_torque": "N m",
                "tau_total_variation": "N m", "tde_error_rms": "N m", "K_hat_mean": "rad/s^2",
                "K_hat_max": "rad/s^2", "lyapunov_share": "1", "lyapunov_ratio_max": "1"}

#: Per-run metrics of a batch, the keys of :func:`tdcontrol.metrics.summary` (each (n_runs, n)).
METRICS = _loop.METRICS
# Noise of a block of runs is drawn before the block runs; this bounds its memory [bytes].
_NOISE_BLOCK_BYTES = 64 * 2**20


@njit(cache=True, parallel=True)
def _batch_kernel(kind, p_all, q0_all, dq0_all, icfg, fcfg_all, gains_all, M_bar_all,
                  n_state_rows, model_kind, model_p_all, ref, dt, substeps, d_amp_all,
                  d_omega_all, d_phase_all, d_step_t_all, d_step_v_all, d_table, noise_all,
                  vel_mode, bounds, wbounds, keep_rows, series_out, metrics_out, wmetrics_out,
                  status_out, value_out, n_done_out, meas_delay, act_delay, eflags, eff,
                  sine_path, pair_path, array_path, fx_path, general):
    """Run ``p_all.shape[0]`` simulations in parallel, one :func:`_loop.simulate_run_fx` each.

    Per-run inputs have the run as their first axis (``noise_all`` shape (R, N+1, n), or
    (R, 0, n) for none); ``keep_rows`` lists the log rows copied into ``series_out``
    (R, K, N+1, n). Outputs: ``metrics_out`` (R, N_METRICS, n), ``wmetrics_out`` (R, W, n),
    ``status_out`` (R, 3), ``value_out`` (R,), ``n_done_out`` (R,). ``eflags``, ``eff``:
    the plant effects of every run (:func:`_loop.simulate_run_fx`). ``sine_path``,
    ``pair_path``, ``array_path``, ``fx_path``, ``general``: the path of every run
    (:func:`_loop.plant_path`), from Python as ``simulate`` passes them (a literal constant
    here would have its own type and compile another specialisation of the loop instead of
    linking the one ``simulate`` compiled).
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
        n_done = _loop.simulate_run_fx(
            kind, p_all[r], q0_all[r], dq0_all[r], icfg, fcfg_all[r], gains_all[r],
            M_bar_all[r], state, model_kind, model_p_all[r], ref, dt, substeps, d_amp_all[r],
            d_omega_all[r], d_phase_all[r], d_step_t_all[r], d_step_v_all[r], d_table,
            noise_all[r], vel_mode, bounds, log, status, value, wbounds, macc, wacc, sine_path,
            pair_path, array_path, fx_path, general, meas_delay, act_delay, eflags, eff)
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
    without adaptation, ``lyapunov_*`` without a switching gain).

    Columns are attributes and items alike: ``batch.rmse is batch["rmse"]``; the per-run
    parameters recorded in :attr:`params` (``batch["m2"]``, ``batch["seed"]``) too.
    :meth:`to_pandas` gives the table as a data frame (one row per run), :meth:`save` and
    :meth:`load` write and read it (``.npz``, checked as :meth:`Result.load
    <tdcontrol.simulation.Result.load>` checks a run).

    Attributes:
        t: sample times [s], shape (N+1,).
        reference: the shared reference, rows ``q_d, dq_d, ddq_d``, shape (N+1, 3, n).
        rmse, rmse_after_1s, max_abs_error: the metrics, each (n_runs, n), in [rad]; so
            are iae [rad s], ise [rad^2 s], itae [rad s^2], rms_torque, tau_total_variation,
            tde_error_rms [N m], K_hat_mean and K_hat_max [rad/s^2], lyapunov_share and
            lyapunov_ratio_max [1] (the hypothesis of the paper's Lyapunov argument,
            :func:`tdcontrol.metrics.lyapunov_share`).
        windows: ``{label: RMSE per run and joint (n_runs, n)}`` of the requested windows.
        status: ``"ok"`` or ``"diverged"`` per run, shape (n_runs,).
        message: what happened to each run (``""`` when it completed).
        n_samples: samples each run kept, shape (n_runs,).
        params: the per-run inputs, as columns: ``seed`` always, and every number that
            differs between the runs: the plant's parameters (``m2``...) and the
            controller's gains (``eta``, ``K_max``...) by their names (``plant_<name>``,
            ``controller_<name>`` when both have one), the disturbance's fields as
            ``disturbance_<field>`` (``disturbance_amplitude``...), ``q0`` and ``dq0``;
            per-joint values are (n_runs, n).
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
    lyapunov_share: np.ndarray
    lyapunov_ratio_max: np.ndarray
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

    def to_pandas(self):
        """The batch as a :class:`pandas.DataFrame`, one row per run (index ``run``): the
        columns of :meth:`table` (the varied inputs of :attr:`params` first, then the metrics
        per joint ``rmse_j1``..., the window RMSEs ``rmse_<label>_j1``..., ``status``,
        ``n_samples``) and ``message``. ``df.attrs["units"]`` maps each metric's name (without
        its joint suffix) to its unit.

        Raises:
            MissingDependency: pandas is not installed (``pip install 'tdcontrol[pandas]'``).
        """
        pd = _pandas("BatchResult.to_pandas")
        df = pd.DataFrame({**self.table(), "message": list(self.message)},
                          index=pd.RangeIndex(self.n_runs, name="run"))
        df.attrs["units"] = {**METRIC_UNITS, **{f"rmse_{label}": "rad" for label in self.windows}}
        return df

    def save(self, path) -> Path:
        """Write the batch to ``path`` (``.npz``), atomically, as :meth:`Result.save
        <tdcontrol.simulation.Result.save>` writes a run: the metrics, windows, parameters,
        kept series, status, messages and settings.

        Returns:
            The path written (``.npz`` appended when ``path`` has another suffix).

        Raises:
            ParameterTypeError: ``path`` is not a path.
            ParameterError: ``path`` is a directory, lies below a file, or cannot be written.
        """
        path = save_path("BatchResult.save", path)
        meta = {"format": "tdcontrol.BatchResult", "format_version": BATCH_FORMAT_VERSION,
                "status": [str(x) for x in self.status], "message": list(self.message),
                "wall_time": float(self.wall_time), "settings": self.settings,
                "windows": list(self.windows), "params": list(self.params),
                "series": list(self.series)}
        arrays = {"t": self.t, "reference": self.reference,
                  "n_samples": np.asarray(self.n_samples, dtype=np.int64)}
        arrays.update({f"m_{name}": getattr(self, name) for name in METRICS})
        arrays.update({f"w_{i}": arr for i, arr in enumerate(self.windows.values())})
        for i, arr in enumerate(self.params.values()):
            arr = np.asarray(arr)
            arrays[f"p_{i}"] = arr.astype(np.int64 if arr.dtype.kind in "iub" else float)
        arrays.update({f"s_{name}": arr for name, arr in self.series.items()})
        write_npz("BatchResult.save", path, meta, arrays)
        return path

    @classmethod
    def load(cls, path) -> BatchResult:
        """Read a batch written by :meth:`save`.

        Raises:
            ResultFileError: the file is missing, truncated, not a tdcontrol batch, of a newer
                format version, or holds arrays or metadata of the wrong type, shape or size
                (checked before the data are decompressed); the message says which.
        """
        arrays, meta = read_batch_file(Path(path), METRICS, SERIES, STATUSES,
                                       BATCH_FORMAT_VERSION)
        for arr in arrays.values():
            arr.setflags(write=False)
        return cls(
            t=arrays["t"], reference=arrays["reference"],
            **{name: arrays[f"m_{name}"] for name in METRICS},
            windows={label: arrays[f"w_{i}"] for i, label in enumerate(meta["windows"])},
            status=np.array(meta["status"]), message=tuple(meta["message"]),
            n_samples=arrays["n_samples"],
            params={name: arrays[f"p_{i}"] for i, name in enumerate(meta["params"])},
            series={name: arrays[f"s_{name}"] for name in meta["series"]},
            wall_time=float(meta["wall_time"]), settings=meta["settings"])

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


@contextmanager
def _threads(own: str, threads) -> Iterator[int]:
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
                   actuation_delay: int = 0, lanes: bool | str | None = None,
                   effects=None) -> BatchResult:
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
            most one disturbance sine, no delays, no series) runs: in SIMD lanes, sixteen runs
            per instruction stream, with the serial numbers bit for bit (every path takes its sines
            and cosines from :mod:`tdcontrol._trig`). ``None`` (default): in lanes when the
            batch qualifies and has at least sixteen runs, else run by run. ``"exact"`` (or
            True): in those lanes, ParameterError naming what prevents it (``"fast"``, the old
            name, is taken as ``"exact"`` with a DeprecationWarning). False: run by run
            through the serial loop.
        effects: one :class:`~tdcontrol.simulation.effects.PlantEffects` for every run, or
            None, as for :func:`~tdcontrol.simulate`; a batch with effects runs run by run
            (not in lanes: ``lanes="exact"`` is refused).

    Returns:
        A :class:`BatchResult`. A run that diverges is reported in its ``status`` and
        ``message``; the other runs complete.

    The number of runs is the length of the per-run sequences (``plant``, ``controller``,
    ``disturbance``, ``seed``, ``q0``, ``dq0``), which must agree; a single object or value is
    shared by every run.
    """
    plan = prepare_batch(plant, controller, trajectory, duration=duration, dt=dt,
                         substeps=substeps, q0=q0, dq0=dq0, disturbance=disturbance, noise=noise,
                         seed=seed, velocity=velocity, bounds=bounds, windows=windows,
                         series=series, measurement_delay=measurement_delay,
                         actuation_delay=actuation_delay, lanes=lanes, effects=effects)
    if plan.stacked is None:
        return _simulate_each(plan)
    out = _Outputs.empty(plan)
    start = time.perf_counter()
    with _threads(plan.common.own, threads) as n_threads, numba.parallel_chunksize(1):
        for lo, hi in _blocks(plan, n_threads):
            _run_block(plan, out, lo, hi)
    wall = time.perf_counter() - start
    return _kernel_result(plan, out, wall, n_threads)


class _Outputs(NamedTuple):
    """What the compiled batch writes, the run first."""

    series: np.ndarray  # (R, len(log_names), N+1 or 0, n)
    metrics: np.ndarray  # (R, N_METRICS, n)
    wmetrics: np.ndarray  # (R, W, n)
    status: np.ndarray  # (R, 3)
    value: np.ndarray  # (R,)
    n_done: np.ndarray  # (R,)

    @classmethod
    def empty(cls, plan: BatchPlan) -> _Outputs:
        n_runs, n, n_keep = plan.n_runs, plan.common.n, len(plan.stacked.log_names)
        return cls(np.full((n_runs, n_keep, plan.t.shape[0] if n_keep else 0, n), np.nan),
                   np.empty((n_runs, _loop.N_METRICS, n)), np.empty((n_runs, len(plan.labels), n)),
                   np.empty((n_runs, 3), dtype=np.int64), np.empty(n_runs),
                   np.empty(n_runs, dtype=np.int64))


def _blocks(plan: BatchPlan, n_threads: int) -> list:
    """``(lo, hi)`` of the blocks of runs, each with its noise drawn before it runs: one block
    without noise, else blocks of bounded memory (whole lanes for every thread)."""
    n_runs = plan.n_runs
    if plan.common.noise is None:
        return [(0, n_runs)]
    per_run = plan.t.shape[0] * plan.common.n * 8
    size = max(n_threads, min(4 * n_threads, _NOISE_BLOCK_BYTES // per_run))
    if plan.stacked.use_lanes:  # whole blocks of lanes for every thread
        unit = _lanes.LANES * n_threads
        size = unit * max(1, _NOISE_BLOCK_BYTES // per_run // unit)
    return [(lo, min(lo + size, n_runs)) for lo in range(0, n_runs, size)]


def _run_block(plan: BatchPlan, out: _Outputs, lo: int, hi: int) -> None:
    """Runs ``lo`` to ``hi - 1``, in lanes or through the parallel kernel, into ``out``."""
    c, a = plan.common, plan.stacked
    n, n_samples = c.n, plan.t.shape[0]
    if c.noise is None:
        noise_block = np.zeros((hi - lo, 0, n))
    else:
        # Each run's noise from its own generator, exactly as simulate() draws it.
        noise_block = np.empty((hi - lo, n_samples, n))
        for j in range(hi - lo):
            noise_block[j] = c.noise_samples(plan.seeds[lo + j])
    sl = slice(lo, hi)
    d_amp, d_omega, d_phase, d_step_t, d_step_v, d_table = a.dist
    if a.use_lanes:
        _compile_notice.before_call(_lanes.lanes_kernel)
        _lanes.lanes_kernel(_lanes.LANES, a.icfg, a.p_all[sl],
                            plan.q0_all[sl], plan.dq0_all[sl], a.fcfg[sl], a.gains[sl],
                            a.M_bar[sl], plan.ref, c.dt, c.substeps, d_amp[sl], d_omega[sl],
                            d_phase[sl], noise_block, c.vel_mode, c.bounds_arr, plan.wbounds,
                            out.metrics[sl], out.wmetrics[sl], out.status[sl], out.value[sl],
                            out.n_done[sl])
        return
    args = (a.kind, a.p_all[sl], plan.q0_all[sl], plan.dq0_all[sl], a.icfg, a.fcfg[sl],
            a.gains[sl], a.M_bar[sl], a.n_rows, a.model_kind, a.model_p[sl], plan.ref, c.dt,
            c.substeps, d_amp[sl], d_omega[sl], d_phase[sl], d_step_t[sl], d_step_v[sl],
            d_table, noise_block, c.vel_mode, c.bounds_arr, plan.wbounds, a.keep_rows,
            out.series[sl], out.metrics[sl], out.wmetrics[sl], out.status[sl], out.value[sl],
            out.n_done[sl], c.measurement_delay, c.actuation_delay, a.eflags, a.eff, *a.path)
    _compile_notice.before_call(_batch_kernel, args=args)  # per plant path, as simulate's
    _batch_kernel(*args)


def _kernel_result(plan: BatchPlan, out: _Outputs, wall: float, n_threads: int) -> BatchResult:
    """The :class:`BatchResult` of a compiled batch from what its kernels wrote."""
    status_out, keep = out.status, plan.keep
    status = np.where(status_out[:, 0] == _loop.OK, "ok", "diverged")
    message = tuple(
        "" if status_out[r, 0] == _loop.OK else divergence_message(
            int(status_out[r, 0]), int(status_out[r, 1]), int(status_out[r, 2]),
            float(out.value[r]), int(out.n_done[r]), plan.t)
        for r in range(plan.n_runs))
    kept = {}
    for c, name in enumerate(plan.stacked.log_names):
        kept[name] = out.series[:, c]
    if "error" in keep:
        kept["error"] = plan.ref[None, :, 0, :] - kept["q"]
        if "q" not in keep:
            del kept["q"]
    metrics = {name: out.metrics[:, m, :].copy() for m, name in enumerate(METRICS)}
    windows = {label: out.wmetrics[:, w, :].copy() for w, label in enumerate(plan.labels)}
    settings = _settings(plan, n_threads, delays=True)
    settings["lanes"] = (plan.lanes or "exact") if plan.stacked.use_lanes else None
    return _batch_result(plan, metrics, windows, status, message, out.n_done, kept, wall,
                         settings)


def _settings(plan: BatchPlan, threads: int, delays: bool) -> dict:
    """A batch's settings record (JSON-able, in the order files are written)."""
    c = plan.common
    # the effects only when on: a batch without them keeps the record it always had
    fx = {} if plan.effects is None else {"effects": plan.effects.to_dict()}
    return c.settings(
        {"n_runs": plan.n_runs, "plant": type(plan.plants[0]).__name__,
         "controller": plan.controllers[0].name},
        {"noise": None if c.noise is None else c.noise.to_dict(), **fx},
        {"windows": plan.window_pairs, "series": list(plan.keep), "threads": threads},
        delays=delays)


def _batch_result(plan: BatchPlan, metrics: dict, windows: dict, status, message, n_samples,
                  kept: dict, wall: float, settings: dict) -> BatchResult:
    """The :class:`BatchResult`: its series and its reference made read-only."""
    for arr in kept.values():
        arr.setflags(write=False)
    plan.ref.setflags(write=False)
    return BatchResult(
        t=plan.t, reference=plan.ref, **metrics, windows=windows, status=status,
        message=message, n_samples=n_samples, params=varied_inputs(plan), series=kept,
        wall_time=wall, settings=settings)


def _simulate_each(plan: BatchPlan) -> BatchResult:
    """A batch of plants that step themselves: each run through ``simulate``, one by one."""
    from ..metrics import summary
    from .closed_loop import simulate

    c, windows, n_runs = plan.common, plan.window_pairs, plan.n_runs
    disturbance = plan.disturbance
    dists = ([None] if disturbance is None else
             [disturbance] if isinstance(disturbance, Disturbance) else list(disturbance))
    n, n_samples = c.n, plan.t.shape[0]
    metrics = {name: np.full((n_runs, n), np.nan) for name in METRICS}
    wmetrics = {label: np.full((n_runs, n), np.nan) for label in windows}
    kept = {name: np.full((n_runs, n_samples, n), np.nan) for name in plan.keep}
    status, message, n_done = [], [], np.empty(n_runs, dtype=np.int64)
    start = time.perf_counter()
    for r in range(n_runs):
        res = simulate(_pick(plan.plants, r), _pick(plan.controllers, r), c.trajectory,
                       duration=c.duration, dt=c.dt, substeps=c.substeps, q0=plan.q0_all[r],
                       dq0=plan.dq0_all[r], disturbance=_pick(dists, r), noise=c.noise,
                       seed=plan.seeds[r], velocity=c.velocity, bounds=c.bounds,
                       measurement_delay=c.measurement_delay,
                       actuation_delay=c.actuation_delay, effects=plan.effects)
        doc = summary(res, windows={k: tuple(pair) for k, pair in windows.items()
                                    if np.any(res.t >= pair[0] - 1e-9 * max(1.0, pair[0]))})
        for name in METRICS:
            metrics[name][r] = [np.nan if x is None else x for x in doc[name]]
        for label, values in doc["windows"].items():
            wmetrics[label][r] = [np.nan if x is None else x for x in values]
        for name in plan.keep:
            series = getattr(res, name)
            kept[name][r, :series.shape[0]] = series
        status.append(res.status)
        message.append(res.message)
        n_done[r] = res.t.shape[0]
    wall = time.perf_counter() - start
    return _batch_result(plan, metrics, wmetrics, np.array(status), tuple(message), n_done, kept,
                         wall, _settings(plan, 1, delays=True))
