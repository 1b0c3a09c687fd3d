"""What :func:`~tdcontrol.simulate_batch` does before it runs: the shared checks of
:func:`._prepare.prepare`, then the per-run arguments (a single object or value for every run,
or one per run) checked, counted and stacked, run first, into the arrays of the parallel
kernel and the SIMD lanes, as a :class:`BatchPlan`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .. import _validate as v
from ..controllers import kernels as CK
from ..controllers.base import Controller
from ..errors import ParameterError, ParameterTypeError, ShapeError
from ..metrics import named_windows
from ..plants.base import Plant
from ..signals import Disturbance, MeasurementNoise
from ..trajectories import Trajectory
from . import _lanes, _loop
from ._prepare import CommonInputs, _read_only, check_instance, model_kernel, prepare
from .effects import effects_kernel

__all__ = ["SERIES", "BatchPlan", "Stacked", "prepare_batch"]

#: Signals a batch can keep in full (``series=``), each (n_runs, N+1, n).
SERIES = ("q", "dq", "tau", "h", "h_hat", "K_hat", "s", "error")
_LOG_ROWS = {"q": _loop.LOG_Q, "dq": _loop.LOG_DQ, "tau": _loop.LOG_TAU, "h": _loop.LOG_H,
             "h_hat": _loop.LOG_H_HAT, "K_hat": _loop.LOG_K_HAT, "s": _loop.LOG_S}


@dataclass(frozen=True, slots=True, eq=False)
class Stacked:
    """The per-run arrays of a batch that runs compiled, the run first (read-only where a
    controller's and a plant's own are, so that one compiled loop serves ``simulate`` too).

    Attributes:
        kind, p_all: the plant kernel's kind and parameters (R, P).
        icfg, fcfg, gains, M_bar, n_rows: the controllers' configuration (icfg shared),
            state rows. model_kind, model_p: a model-based law's model kernel (R, P').
        dist: ``(amp, omega, phase, step_time, step_value, table)`` of the disturbances.
        log_names, keep_rows: the log rows kept in full (``error`` needs ``q``).
        use_lanes: the batch runs in SIMD lanes.
        eflags, eff: the plant effects of every run (:func:`.effects.effects_kernel`).
        path: the fused loop's plant path for every run (:func:`._loop.plant_path`).
    """

    kind: int
    p_all: np.ndarray
    icfg: np.ndarray
    fcfg: np.ndarray
    gains: np.ndarray
    M_bar: np.ndarray
    n_rows: int
    model_kind: int
    model_p: np.ndarray
    dist: tuple
    log_names: list
    keep_rows: np.ndarray
    use_lanes: bool
    eflags: int = 0
    eff: np.ndarray | None = None
    path: tuple = ()


@dataclass(frozen=True, slots=True, eq=False)
class BatchPlan:
    """A batch, checked: the shared inputs, the per-run ones and, unless its plants run one by
    one through ``simulate`` (``stacked`` None), the stacked arrays.

    Attributes:
        common: :class:`~._prepare.CommonInputs`. plants, controllers: one, or one per run.
        disturbance: as given. n_runs, seeds (per run), keep (series names), lanes (mode).
        t, ref: the time grid and the reference (N+1, 3, n). labels, wbounds, window_pairs:
            the RMSE windows. q0_all, dq0_all: per-run initial states (R, n).
        effects: the :class:`~.effects.PlantEffects` of every run, or None.
    """

    common: CommonInputs
    plants: list
    controllers: list
    disturbance: object
    n_runs: int
    seeds: list
    keep: tuple
    lanes: str | None
    t: np.ndarray
    ref: np.ndarray
    labels: list
    wbounds: np.ndarray
    window_pairs: dict
    q0_all: np.ndarray
    dq0_all: np.ndarray
    stacked: Stacked | None
    effects: object = None


def prepare_batch(plant, controller, trajectory, *, duration, dt, substeps, q0, dq0,
                  disturbance, noise, seed, velocity, bounds, windows, series,
                  measurement_delay, actuation_delay, lanes, effects=None) -> BatchPlan:
    """Check the arguments of :func:`~tdcontrol.simulate_batch` and stack its runs."""
    own = "simulate_batch"
    plants, controllers, n_runs = _runs(own, plant, controller, trajectory, disturbance, noise,
                                        seed, q0, dq0)
    first = controllers[0]
    n = first.n
    common = prepare(own, trajectory, noise, n=n, joints="the controller",
                     controller_dt=first.dt, dt=dt, duration=duration, substeps=substeps,
                     velocity=velocity, bounds=bounds, measurement_delay=measurement_delay,
                     actuation_delay=actuation_delay)
    seeds = _seeds(own, seed, n_runs)
    keep = _series_names(own, series)
    lanes = _lane_mode(own, lanes)
    steps, substeps = common.steps, common.substeps
    stages = 2 * steps * substeps + 1 if disturbance is not None else 0
    v.check_memory(own, "duration", common.duration,
                   8.0 * ((steps + 1) * (n * (n_runs * (len(keep) + 1) + 7) + 1)
                          + stages * (n + 1)),
                   f"{n_runs} runs x {steps + 1} samples x {n} joints, {stages} disturbance "
                   "stages", "shorten duration, raise dt, keep fewer series or split the runs")
    t = np.arange(steps + 1) * common.dt
    q_d, dq_d, ddq_d = trajectory.sample(t)
    ref = _read_only(np.stack([q_d, dq_d, ddq_d], axis=1))
    labels, wbounds, window_pairs = _window_bounds(own, windows, t)
    # Plants that step themselves (no compiled kernel) run one by one.
    each = any(plant.kernel() is None for plant in plants)
    if each and lanes:
        raise ParameterError(f"{own}.lanes={lanes!r}: the lanes run the two-link arm's "
                             f"compiled kernel, not {type(plants[0]).__name__}", owner=own,
                             name="lanes", value=lanes)
    stacks = None if each else _stacks(common, plants, controllers, disturbance, n_runs)
    q0_all = _read_only(_per_run_array(own, "q0", q0, n, n_runs, q_d[0]))
    dq0_all = _read_only(_per_run_array(own, "dq0", dq0, n, n_runs, np.zeros(n)))
    fx = effects_kernel(own, effects, n)
    stacked = None if each else _stacked(common, stacks, keep, lanes, n_runs, fx, effects)
    return BatchPlan(common, plants, controllers, disturbance, n_runs, seeds, keep, lanes, t,
                     ref, labels, wbounds, window_pairs, q0_all, dq0_all, stacked,
                     effects if fx[0] else None)


def _runs(own: str, plant, controller, trajectory, disturbance, noise, seed, q0, dq0):
    """``(plants, controllers, n_runs)``: the type checks of the per-run arguments and their
    common number of runs."""
    plants = _as_runs(own, "plant", plant, Plant, None)
    controllers = _as_runs(own, "controller", controller, Controller, None)
    if not controllers[0].has_kernel:
        raise ParameterError(
            f"{own}.controller: {type(controllers[0]).__name__} has no compiled kernel (a "
            "task-space controller); run it with simulate()", owner=own, name="controller")
    check_instance(own, "trajectory", trajectory, Trajectory)
    check_instance(own, "noise", noise, MeasurementNoise, optional=True)
    lengths = {"plant": len(plants), "controller": len(controllers)}
    if disturbance is not None and not isinstance(disturbance, Disturbance):
        lengths["disturbance"] = len(_as_runs(own, "disturbance", disturbance, Disturbance,
                                              None))
    if isinstance(seed, Sequence | np.ndarray) and not isinstance(seed, str | bytes):
        lengths["seed"] = len(seed)
    for name, value in (("q0", q0), ("dq0", dq0)):
        if value is not None and np.ndim(value) == 2:
            lengths[name] = np.shape(value)[0]
    return plants, controllers, _n_runs(own, lengths)


def _stacks(common: CommonInputs, plants, controllers, disturbance, n_runs: int) -> tuple:
    """The plants', the controllers' and the disturbances' arrays, run first."""
    own, n = common.own, common.n
    kind, p_all = _stack_kernels(own, plants, n, n_runs)
    ctrl = _stack_controllers(own, controllers, n_runs)
    return kind, p_all, ctrl, _stack_disturbances(common, disturbance, n_runs)


def _stacked(common: CommonInputs, stacks: tuple, keep: tuple, lanes, n_runs: int, fx: tuple,
             effects) -> Stacked:
    """The stacked arrays and how the batch runs them: in lanes or through the serial loop,
    keeping which log rows; with plant effects ``fx = (flags, eff)`` through the serial loop
    (the lanes integrate the plain arm)."""
    own, n = common.own, common.n
    kind, p_all, (icfg, fcfg, gains, M_bar, n_rows, model_kind, model_p), dist = stacks
    # "error" is q_d - q, computed from q afterwards.
    log_names = [name for name in keep if name != "error"]
    if "error" in keep and "q" not in log_names:
        log_names.append("q")
    keep_rows = np.array([_LOG_ROWS[name] for name in log_names], dtype=np.int64)
    d_amp, _, _, d_step_t, _, d_table = dist
    why_not = _lanes.qualifies(kind, n, icfg, gains, d_amp, d_step_t, d_table,
                               common.measurement_delay, common.actuation_delay, len(log_names))
    if fx[0] and not why_not:
        why_not = f"plant effects ({', '.join(effects.active)}) run in the serial loop"
    if lanes and why_not:
        raise ParameterError(f"{own}.lanes={lanes!r}: {why_not}", owner=own, name="lanes",
                             value=lanes)
    use_lanes = not why_not and (lanes is not None or n_runs >= _lanes.LANES) and lanes != ""
    # Read-only like a controller's and a plant's own arrays: then the batch calls the loop
    # with the argument types of simulate(), and one compiled (and cached) loop serves both.
    for arr in (p_all, icfg, fcfg, gains, M_bar, model_p):
        arr.setflags(write=False)
    path = _loop.plant_path(kind, n, fx[0], d_amp, dist[1], dist[2], d_step_t, d_table,
                            paper_step=CK.paper_step(icfg, gains),
                            delays=(common.measurement_delay, common.actuation_delay))
    return Stacked(kind, p_all, icfg, fcfg, gains, M_bar, n_rows, model_kind, model_p, dist,
                   log_names, keep_rows, use_lanes, fx[0], fx[1], path)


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
            mk = model_kernel(ctrl)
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


def _stack_disturbances(common: CommonInputs, disturbance, n_runs: int):
    """Per-run disturbance arrays (``CommonInputs.disturbance_spec`` of each run's)."""
    own, n = common.own, common.n
    zeros = np.zeros((0, n))

    def spec_of(d):
        return common.disturbance_spec(d, n)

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
    labels = named_windows(own, windows)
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


def _lane_mode(own: str, lanes) -> str | None:
    """``lanes=`` as ``None`` (automatic), ``"exact"`` or ``""`` (off); ``"fast"`` is the old
    name of the packed trigonometry that the exact lanes (and every path) now use, taken as
    ``"exact"`` with a DeprecationWarning."""
    if lanes is None:
        return None
    if isinstance(lanes, bool | np.bool_):
        return "exact" if lanes else ""
    if isinstance(lanes, str) and lanes == "fast":
        warnings.warn(f"{own}(lanes='fast') is deprecated: the lanes' packed sine and cosine "
                      "are now the simulator's own in every path, so lanes='exact' (or the "
                      "default) is as fast and gives the serial numbers bit for bit",
                      DeprecationWarning, stacklevel=4)
        return "exact"
    if isinstance(lanes, str) and lanes == "exact":
        return lanes
    raise ParameterError(f"{own}.lanes must be None, True, False, 'exact' or 'fast', got "
                         f"{v.fmt(lanes)}", owner=own, name="lanes", value=lanes)
