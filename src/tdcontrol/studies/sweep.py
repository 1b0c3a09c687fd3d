"""Parameter sweeps at scale: a TOML spec, one Parquet file per chunk of runs, resumption.

A sweep runs one controller on one case over a set of parameter *points* (a grid, a random
sample, or the product of both) times Monte Carlo *draws* of the scenario (disturbance
amplitude and phase, payload ``m2``, noise seed). The case is one of the paper's (1, 2, 3) or
any case of the catalogue by name (:func:`tdcontrol.cases.available`: ``"case2-noiseB"``, the
robot scenarios ``"panda-payload"``, ``"ur5-tracking"``...; their parameters are the overrides
of :func:`tdcontrol.cases.load`, and the ``"payload"`` draw, of the paper arm's ``m2``, applies
only to the cases with that arm). Run ``r`` is draw
``r % mc_runs`` of point ``r // mc_runs``; every point sees the same draws (common random
numbers), so points are compared on the same scenarios.

>>> from tdcontrol.studies import sweep
>>> spec = sweep.load_spec("examples/sweep.toml")
>>> report = sweep.run_sweep(spec, "out/sweep", n_workers=2)     # or scheduler="tcp://..."
>>> table = sweep.read_results("out/sweep")                       # a pyarrow.Table

Results on disk (``OUT`` is the output directory)::

    OUT/sweep.json                   the normalised spec, its hash, the chunk size
    OUT/runs/chunk-000000.parquet    one file per completed chunk of runs
    OUT/plots/*.png                  metric against each parameter, heatmaps over pairs

Each Parquet row is one run: ``run`` (index), ``point``, ``mc`` (draw index), ``case``,
``controller``, one column per parameter given to :func:`tdcontrol.paper.run` (fixed, swept and
drawn), ``seed`` (the noise seed), every metric of :func:`tdcontrol.metrics.summary` flattened
per joint (``rmse_j1``, ``rmse_j2``, ``tau_total_variation_j1``...; NaN for a run that did not
finish), ``status`` (``"ok"``, ``"diverged"`` or ``"invalid"`` for parameters the controller
rejects) and ``message``.

Resumption: chunk ``c`` holds runs ``c * chunk_size`` to ``(c + 1) * chunk_size - 1``, so chunk
ids follow from the spec and the chunk size alone. A chunk file is written to a temporary name
and renamed once complete, so it exists whole or not at all; a rerun skips the chunks whose file
exists and refuses to mix sweeps (the hash of the spec must match ``sweep.json``). An
interrupted sweep, rerun, therefore ends with every run exactly once. The hash covers the spec,
not the code: resuming under another tdcontrol version warns that the rows come from both.

Spec format (TOML; see ``examples/sweep.toml``)::

    [sweep]                      # name (default: the file's stem), case (1, 2, 3 or a
    name = "eta-K_max"           # catalogue name such as "panda-payload"), controller
    case = 1                     # ("antsm"), chunk_size (default 100)
    controller = "antsm"
    [fixed]                      # overrides of paper.run shared by every run
    duration = 2.0
    [grid]                       # lists of values; the sweep takes their Cartesian product
    eta = [5.0, 20.0, 80.0]
    [random]                     # `samples` points drawn with `seed`, crossed with the grid
    samples = 20
    seed = 0
    [random.params]              # {low, high[, log][, int]} or {choices = [...]}
    rho1 = { low = 0.5, high = 20.0, log = true }
    [monte_carlo]                # runs per point, base seed, what each draw varies
    runs = 4
    seed = 0
    draws = ["disturbance", "payload", "noise"]
    amplitude = [0.5, 1.5]       # disturbance amplitude range [N m]
    payload_spread = 0.2         # m2 drawn in nominal * [1 - spread, 1 + spread]
    [plot]
    metric = "rmse"              # a combined metric (below) or a column such as "rmse_j1"
    [effects]                    # plant effects of every run (tdcontrol.PlantEffects), as
    encoder_counts = 4096        # a run file's [plant.effects]; swept by grid or random
    stribeck = { Fs = 8.0, Fc = 5.0, vs = 0.05 }   # parameters named "effects.<name>"

Plant effects: the ``[effects]`` table holds the arguments of :class:`tdcontrol.PlantEffects`
(``stribeck``, ``lugre`` and ``torque_ripple`` as tables of theirs) for every run. An effect
parameter is swept by its flat name in ``[grid]`` or ``[random.params]``:
``"effects.actuator_bandwidth" = [500.0, 2000.0]``, ``"effects.stribeck.Fs" = [...]`` (quoted
keys, or the nested tables ``[grid.effects]``, ``[grid.effects.stribeck]``); the swept value
replaces the table's. Every run's row has a column ``effects.<name>`` per effect parameter,
fixed or swept. Effects run on the paper's arm and on the robot scenarios (MuJoCo).

Without a ``[monte_carlo]`` table every point runs once, on the nominal scenario, with seed 0;
with one, ``draws`` defaults to all three kinds (those that apply to the case: a robot
scenario has no ``m2``).

Execution: every run goes through the one runner, :func:`run_chunk`, which runs the runs of a
chunk that share their structure as one batch (:func:`tdcontrol.simulation.simulate_batch`) and
gives, bit for bit, the metrics of ``paper.run(...).metrics()``; a chunk runs in this process
or, as one task, on a Dask worker (:mod:`tdcontrol.studies.distributed`), with the same rows.

A combined metric merges the joints of a per-joint metric: the root mean square over joints for
``rmse`` and ``rmse_after_1s`` (the RMS of the error over every joint and sample), the maximum for
``max_abs_error`` and ``K_hat_max``, the mean for ``K_hat_mean``, the sum for the others.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from .._progress import ProgressBar
from .._toml import read_toml
from .._version import __version__
from ..cases import catalogue, paper
from ..errors import (
    MissingDependency,
    ParameterError,
    ParameterTypeError,
    ShapeError,
)
from ..simulation.closed_loop import DELAY_NAMES
from ..simulation.effects import (
    EFFECT_PARAMETERS,
    LuGre,
    PlantEffects,
    Stribeck,
    TorqueRipple,
    flat_effects,
    nested_effects,
)
from ._sweep_store import chunk_metadata, scan_chunks
from .runner import (
    COMBINED_METRICS,
    _digest,
    combined_metric,
    metric_columns,
    run_chunk,
    run_specs,
)

__all__ = [
    "SweepSpec",
    "SweepReport",
    "load_spec",
    "draw_scenarios",
    "run_specs",
    "run_sweep",
    "read_results",
    "table_columns",
    "combined_metric",
    "plot_metric",
    "plot_heatmap",
    "plot_sweep",
    "metric_columns",
    "DRAWS",
    "COMBINED_METRICS",
    "SPEC_FORMAT",
    "DEFAULT_CHUNK_SIZE",
]

#: Version of the normalised spec; part of the hash, so a format change never resumes old data.
#: 2: the run plan no longer depends on the order of keys in the file (grid and random
#: parameters are taken in sorted order), which the hash, built on sorted keys, always assumed.
SPEC_FORMAT = 2
DEFAULT_CHUNK_SIZE = 100
#: Most runs of one sweep (grid points x random samples x Monte Carlo runs) and most Monte Carlo
#: draws: their lists are built in memory.
MAX_RUNS = 10**7
#: What a Monte Carlo draw can vary: the disturbance's amplitude and phase, the payload mass
#: ``m2`` and the noise seed.
DRAWS = ("disturbance", "payload", "noise")
_DRAW_COLUMNS = {"disturbance": ("disturbance_amplitude", "disturbance_phase"),
                 "payload": ("m2",)}
_DEFAULT_AMPLITUDE = (0.5, 1.5)
_DEFAULT_PAYLOAD_SPREAD = 0.2
#: Overrides of paper.run whose values are whole numbers; every other number is stored as float
#: so that a column has one type in every chunk.
_INT_OVERRIDES = ("substeps", *DELAY_NAMES)
_PARAM_NAMES = tuple(name for name in paper.OVERRIDES if name != "seed")
_RESERVED = ("run", "point", "mc", "case", "controller", "seed", "status", "message")
_SECTIONS = ("sweep", "fixed", "grid", "random", "monte_carlo", "plot", "effects")
#: The prefix of an effect parameter's name in [grid] and [random.params] and of its column.
_FX = "effects."
_FX_NAMES = tuple(_FX + name for name in EFFECT_PARAMETERS)
_SWEEP_KEYS = ("name", "case", "controller", "chunk_size")
_RANDOM_KEYS = ("samples", "seed", "params")
_MC_KEYS = ("runs", "seed", "draws", "amplitude", "payload_spread")
_PLOT_KEYS = ("metric",)
_DIST_KEYS = ("low", "high", "log", "int", "choices")
_COMBINE = {"rmse": "rms", "rmse_after_1s": "rms", "max_abs_error": "max", "K_hat_max": "max",
            "K_hat_mean": "mean"}


def _spec_error(message: str, name: str = "spec") -> ParameterError:
    return ParameterError(message, owner="SweepSpec", name=name)


# -- scenario draws -----------------------------------------------------------------------------

def draw_scenarios(n: int, seed: int = 0, *, draws: Sequence[str] = DRAWS,
                   amplitude: Sequence[float] = _DEFAULT_AMPLITUDE,
                   payload_spread: float = _DEFAULT_PAYLOAD_SPREAD,
                   m2: float | None = None) -> list[dict]:
    """The Monte Carlo scenarios ``0..n-1``: the same list for the same arguments, wherever
    and whenever it is drawn, and the draws of :func:`tdcontrol.paper.monte_carlo` (same
    ``seed``, all three kinds drawn), so a sweep or an Optuna trial over these scenarios runs
    the runs of that Monte Carlo study.

    Draw ``i`` uses the generator ``default_rng(SeedSequence(seed).spawn(n)[i])`` (its values
    do not depend on ``n``) and takes, in this order, whichever kinds are asked for:

    * ``"disturbance"``: ``disturbance_amplitude`` uniform in ``amplitude`` [N m] and
      ``disturbance_phase`` uniform in [0, 2 pi) [rad] (the paper: 1 N m, phase 0);
    * ``"payload"``: ``m2 = m2_nominal * (1 + u)``, ``u`` uniform in
      ``[-payload_spread, payload_spread]`` [kg];
    * ``"noise"``: the run's noise seed, an integer drawn from the same generator; without it
      every draw uses ``seed`` itself.

    Args:
        n: number of draws (>= 1). seed: base seed (>= 0).
        draws: any of :data:`DRAWS`.
        amplitude: ``(low, high)`` [N m], 0 <= low <= high.
        payload_spread: relative half-width of the payload draw, in [0, 1).
        m2: nominal tip mass [kg]; default the paper's 1 kg.

    Returns:
        ``n`` dicts ``{"seed": int, <drawn override>: value, ...}``.
    """
    own = "draw_scenarios"
    n = v.check_int(own, "n", n, lo=1, hi=MAX_RUNS)
    seed = v.check_int(own, "seed", seed, lo=0)
    if isinstance(draws, str):
        draws = (draws,)
    draws = tuple(v.check_choice(own, "draws", d, DRAWS) for d in draws)
    amp = v.check_array(own, "amplitude", amplitude, (2,))
    if not 0.0 <= amp[0] <= amp[1]:
        raise ParameterError(f"{own}.amplitude must be (low, high) with 0 <= low <= high, got "
                             f"{v.fmt(amp)}", owner=own, name="amplitude", value=amplitude)
    spread = v.check_number(own, "payload_spread", payload_spread, lo=0.0, hi=1.0, hi_open=True)
    m2 = paper.ARM_PARAMS["m2"] if m2 is None else v.check_number(own, "m2", m2, lo=0.0,
                                                                   lo_open=True)
    # The draw stream of paper.monte_carlo, phase over a whole period; every kind is always
    # drawn, so that adding or removing one leaves the others' values unchanged.
    values, seeds = paper.monte_carlo_draws(n, seed, amplitude=amp, phase=(0.0, 2 * math.pi),
                                            payload_spread=spread, m2=m2)
    out = []
    for (a, phase, payload), noise_seed in zip(values, seeds, strict=True):
        row = {"seed": int(noise_seed) if "noise" in draws else seed}
        if "disturbance" in draws:
            row["disturbance_amplitude"] = float(a)
            row["disturbance_phase"] = float(phase)
        if "payload" in draws:
            row["m2"] = float(payload)
        out.append(row)
    return out


# -- the spec -----------------------------------------------------------------------------------

def _normalise_value(name: str, value, where: str):
    """A TOML value as stored in the spec and the Parquet columns (numbers as float, except the
    integer overrides)."""
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, int | float):
        _check_float_range(name, value, where)
        if name in _INT_OVERRIDES:
            if not (isinstance(value, int) or (math.isfinite(value) and value.is_integer())):
                raise _spec_error(f"SweepSpec.{where}.{name} must be a whole number, got "
                                  f"{v.fmt(value)}", name)
            return int(value)
        return float(value)
    if isinstance(value, list) and value and all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in value):
        for x in value:
            _check_float_range(name, x, where)
        return [float(x) for x in value]
    raise _spec_error(f"SweepSpec.{where}.{name} must be a number, a string, true/false or a "
                      f"list of numbers (one per joint), got {v.fmt(value)}", name)


def _check_float_range(name: str, value, where: str) -> None:
    """Refuse an integer beyond a float's range (TOML integers have no limit; the spec and its
    Parquet columns hold numbers as float64)."""
    if isinstance(value, int) and abs(value) > _FLOAT_MAX:
        raise _spec_error(f"SweepSpec.{where}.{name} must be {v.FLOAT64_RANGE}, got "
                          f"{v.fmt(value)}", name)


_FLOAT_MAX = float(np.finfo(np.float64).max)


def _kind(value) -> str:
    for kind, types in (("true/false", bool), ("a string", str), ("a list", list),
                        ("a number", int | float)):
        if isinstance(value, types):
            return kind
    return type(value).__name__  # pragma: no cover - _normalise_value admits no other


def _check_one_kind(name: str, values: list, where: str) -> None:
    """Refuse a list of values of mixed kinds (``[5.0, "x"]``): every run's rows go into one
    Parquet column, which has one type, so such a sweep could be run but never read."""
    first = _kind(values[0])
    for x in values[1:]:
        if _kind(x) != first:
            raise _spec_error(f"SweepSpec.{where} must hold values of one kind, got "
                              f"{v.fmt(values[0])} ({first}) and {v.fmt(x)} ({_kind(x)})", name)


def _param_names(case: int | str) -> tuple[str, ...]:
    """The parameters a sweep of ``case`` may set: the overrides of paper.run, or of
    cases.load for a catalogue name, but ``seed`` (drawn or fixed by the sweep)."""
    if isinstance(case, str):
        return tuple(name for name in catalogue.override_names(case) if name != "seed")
    return _PARAM_NAMES


def _check_names(table: Mapping, where: str, names: Sequence[str] = _PARAM_NAMES) -> None:
    for name in table:
        if name in _RESERVED:
            raise _spec_error(f"SweepSpec.{where}: {name!r} is not a parameter (it is a column "
                              "the sweep fills in)", name)
    v.check_no_unknown(f"SweepSpec.{where}", table, names, what="parameter")


def _param_table(table, where: str, names: Sequence[str] = _PARAM_NAMES) -> dict:
    """A table whose keys are parameters of the case's run."""
    if not isinstance(table, Mapping):
        raise _spec_error(f"SweepSpec.{where} must be a table, got {v.fmt(table)}", where)
    _check_names(table, where, names)
    return dict(table)


def _effect_axes(table, where: str) -> tuple[dict, dict]:
    """``(params, effect_params)``: ``table`` without and with its effect parameters, these by
    their flat names (``"effects.stribeck.Fs"``), given quoted or as nested tables
    (``[grid.effects.stribeck]``); a leaf is a value (``[grid]``) or a distribution
    (``[random.params]``)."""
    if not isinstance(table, Mapping):
        raise _spec_error(f"SweepSpec.{where} must be a table, got {v.fmt(table)}", where)
    params, fx = {}, {}

    def walk(prefix, value):
        if prefix in _FX_NAMES:
            fx[prefix] = value
        elif isinstance(value, Mapping) and any(n.startswith(prefix + ".") for n in _FX_NAMES):
            for key, inner in value.items():
                walk(f"{prefix}.{key}", inner)
        else:
            v.check_no_unknown(f"SweepSpec.{where}", {prefix: value}, _FX_NAMES,
                               what="effect parameter")

    for key, value in table.items():
        if key == "effects" or key.startswith(_FX):
            walk(key, value)
        else:
            params[key] = value
    return params, fx


def _effects_table(table) -> dict:
    """The checked ``[effects]`` table, by flat name (numbers as float, lists of numbers as
    lists of float). Its parts may lack arguments that a grid or random parameter gives."""
    if not isinstance(table, Mapping):
        raise _spec_error(f"SweepSpec.effects must be a table, got {v.fmt(table)}", "effects")
    v.check_no_unknown("SweepSpec.effects", table, PlantEffects.__dataclass_fields__,
                       what="key")
    flat = flat_effects(table)
    for name, value in table.items():
        if name in ("stribeck", "lugre", "torque_ripple") and not isinstance(value, Mapping):
            raise _spec_error(f"SweepSpec.effects.{name} must be a table of its arguments, got "
                              f"{v.fmt(value)}", name)
    v.check_no_unknown("SweepSpec.effects", flat, EFFECT_PARAMETERS, what="parameter")
    out = {}
    for name, value in flat.items():
        if isinstance(value, bool | str):
            raise _spec_error(f"SweepSpec.effects.{name} must be a number or a list of numbers "
                              f"(one per joint), got {v.fmt(value)}", name)
        out[name] = _normalise_value(name, value, "effects")
    return out


def _check_effect_parts(effects: dict | None, swept) -> None:
    """Every friction or ripple model the runs have gets all its required arguments, from the
    ``[effects]`` table or swept (flat names, without the ``effects.`` prefix)."""
    given = set(effects or {}) | set(swept)
    for part, cls in (("stribeck", Stribeck), ("lugre", LuGre), ("torque_ripple", TorqueRipple)):
        mine = {name.partition(".")[2] for name in given if name.startswith(part + ".")}
        if not mine:
            continue
        required = [f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING]
        missing = [name for name in required if name not in mine]
        if missing:
            raise _spec_error(f"SweepSpec.effects.{part} needs {', '.join(required)} (in "
                              f"[effects] or swept as effects.{part}.<name>); missing: "
                              f"{', '.join(missing)}", part)


def _check_sweep_case(case) -> int | str:
    """The paper's case number, or a name of the catalogue (a paper entry's name stays a
    name: its rows say which)."""
    if isinstance(case, str):
        return v.check_choice("SweepSpec.sweep", "case", case, catalogue.available())
    if isinstance(case, bool) or not isinstance(case, int) or case not in paper.CASES:
        raise _spec_error(f"SweepSpec.sweep.case must be one of 1, 2, 3, got {v.fmt(case)} "
                          f"(or a case name of the catalogue: "
                          f"{', '.join(catalogue.available())})", "case")
    return case


def _case_draws(case: int | str) -> tuple[str, ...]:
    """The draws that apply to ``case``: ``"payload"`` needs the paper arm's ``m2``."""
    return tuple(d for d in DRAWS if d != "payload" or "m2" in _param_names(case))


def _case_joints(case: int | str) -> int:
    return catalogue.joints(case) if isinstance(case, str) else paper.arm().n


def _check_keys(table, where: str, allowed: Sequence[str]) -> dict:
    if not isinstance(table, Mapping):
        raise _spec_error(f"SweepSpec.{where} must be a table, got {v.fmt(table)}", where)
    v.check_no_unknown(f"SweepSpec.{where}", table, allowed, what="key")
    return dict(table)


def _check_distribution(name: str, dist) -> dict:
    where = f"random.params.{name}"
    d = _check_keys(dist, where, _DIST_KEYS)
    if "choices" in d:
        if set(d) != {"choices"}:
            raise _spec_error(f"SweepSpec.{where}: 'choices' excludes low/high/log/int", name)
        choices = d["choices"]
        if not isinstance(choices, list) or not choices:
            raise _spec_error(f"SweepSpec.{where}.choices must be a non-empty list, got "
                              f"{v.fmt(choices)}", name)
        choices = [_normalise_value(name, c, where) for c in choices]
        _check_one_kind(name, choices, f"{where}.choices")
        return {"choices": choices}
    if "low" not in d or "high" not in d:
        raise _spec_error(f"SweepSpec.{where} must give low and high (or choices)", name)
    low = v.check_number(f"SweepSpec.{where}", "low", d["low"])
    high = v.check_number(f"SweepSpec.{where}", "high", d["high"])
    log = v.check_bool(f"SweepSpec.{where}", "log", d.get("log", False))
    integer = v.check_bool(f"SweepSpec.{where}", "int", d.get("int", False))
    if not low <= high:
        raise _spec_error(f"SweepSpec.{where} must have low <= high, got low = {v.fmt(low)}, "
                          f"high = {v.fmt(high)}", name)
    if log and low <= 0:
        raise _spec_error(f"SweepSpec.{where}.low must be > 0 with log = true, got "
                          f"{v.fmt(low)}", name)
    if integer and (low != int(low) or high != int(high)):
        raise _spec_error(f"SweepSpec.{where}: low and high must be whole numbers with "
                          f"int = true, got {v.fmt(low)}, {v.fmt(high)}", name)
    return {"low": low, "high": high, "log": log, "int": integer}


def _sample(dist: Mapping, rng: np.random.Generator):
    if "choices" in dist:
        return dist["choices"][int(rng.integers(len(dist["choices"])))]
    if dist["int"]:
        if dist["log"]:
            x = math.exp(rng.uniform(math.log(dist["low"]), math.log(dist["high"] + 1)))
            return int(min(math.floor(x), dist["high"]))
        return int(rng.integers(int(dist["low"]), int(dist["high"]) + 1))
    if dist["log"]:
        return float(math.exp(rng.uniform(math.log(dist["low"]), math.log(dist["high"]))))
    return float(rng.uniform(dist["low"], dist["high"]))


def _monte_carlo_table(data: Mapping, case) -> dict:
    """The checked ``[monte_carlo]`` section of a spec for ``case``: runs, seed, the draws
    (those that apply to the case; the payload draw varies the paper arm's ``m2``), the
    disturbance amplitude range [N m] and the payload spread (a fraction)."""
    mc_in = _check_keys(data.get("monte_carlo", {}), "monte_carlo", _MC_KEYS)
    applicable = _case_draws(case)
    draws = mc_in.get("draws", list(applicable) if "monte_carlo" in data else [])
    if isinstance(draws, str) or not isinstance(draws, list):
        raise _spec_error(f"SweepSpec.monte_carlo.draws must be a list of "
                          f"{', '.join(DRAWS)}, got {v.fmt(draws)}", "draws")
    draws = [v.check_choice("SweepSpec.monte_carlo", "draws", d, DRAWS) for d in draws]
    for d in draws:
        if d not in applicable:
            raise ParameterError(
                f"SweepSpec.monte_carlo.draws must be among {', '.join(applicable)} for "
                f"case {case!r} (the payload draw varies the paper arm's m2), got {d!r}",
                owner="SweepSpec.monte_carlo", name="draws", value=d)
    amp = v.check_array("SweepSpec.monte_carlo", "amplitude",
                        mc_in.get("amplitude", list(_DEFAULT_AMPLITUDE)), (2,))
    mc = {"runs": v.check_int("SweepSpec.monte_carlo", "runs", mc_in.get("runs", 1), lo=1),
          "seed": v.check_int("SweepSpec.monte_carlo", "seed", mc_in.get("seed", 0), lo=0),
          "draws": sorted(set(draws), key=DRAWS.index),
          "amplitude": [float(amp[0]), float(amp[1])],
          "payload_spread": v.check_number(
              "SweepSpec.monte_carlo", "payload_spread",
              mc_in.get("payload_spread", _DEFAULT_PAYLOAD_SPREAD), lo=0.0, hi=1.0,
              hi_open=True)}
    if not 0.0 <= mc["amplitude"][0] <= mc["amplitude"][1]:
        raise _spec_error("SweepSpec.monte_carlo.amplitude must be [low, high] with "
                          f"0 <= low <= high, got {v.fmt(mc['amplitude'])}", "amplitude")
    return mc


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A sweep: what to run, not where. Build it with :func:`load_spec` or
    :meth:`from_dict`; the fields are the normalised sections of the TOML file.

    Attributes:
        name: label of the sweep (plots, messages). case: the paper's case, 1-3, or a case
            name of the catalogue (:func:`tdcontrol.cases.available`).
        controller: ``"antsm"``, ``"cntsm"``, ``"ntsm"``, ``"tdc"`` or ``"computed-torque"``
            (or another controller of the case, :func:`tdcontrol.cases.catalogue.controllers`).
        fixed: overrides of :func:`tdcontrol.paper.run` (of :func:`tdcontrol.cases.load` for
            a name) shared by every run.
        grid: parameter -> list of values; their Cartesian product, in the order given.
        random: ``{"samples", "seed", "params": {name: distribution}}`` or None.
        monte_carlo: ``{"runs", "seed", "draws", "amplitude", "payload_spread"}``.
        chunk_size: runs per chunk unless the command line says otherwise.
        plot_metric: the metric the plots show.
        effects: the ``[effects]`` table by flat name (``{"stribeck.Fs": 8.0, ...}``), or
            None without one; the plant effects of a run are these with the run's swept
            ``effects.<name>`` parameters in place.
    """

    name: str
    case: int | str = 1
    controller: str = "antsm"
    fixed: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    random: dict | None = None
    monte_carlo: dict = field(default_factory=dict)
    chunk_size: int = DEFAULT_CHUNK_SIZE
    plot_metric: str = "rmse"
    effects: dict | None = None

    @classmethod
    def from_dict(cls, data: Mapping, *, name: str = "sweep", check: bool = True) -> SweepSpec:
        """A spec from the parsed TOML document ``data`` (see the module docstring).

        Args:
            data: the document as a mapping of sections.
            name: the name when ``[sweep]`` gives none.
            check: run one very short simulation of the first point, so that a parameter the
                controller rejects fails here rather than in every run.

        Raises:
            ParameterError: unknown section, key or parameter, a value of the wrong kind, a
                parameter both swept and drawn, an empty sweep.
        """
        data = _check_keys(data, "document", _SECTIONS)
        head = _check_keys(data.get("sweep", {}), "sweep", _SWEEP_KEYS)
        label = head.get("name", name)
        if not isinstance(label, str) or not label:
            raise _spec_error(f"SweepSpec.sweep.name must be a non-empty string, got "
                              f"{v.fmt(label)}", "name")
        case = _check_sweep_case(head.get("case", 1))
        controller = v.check_choice(
            "SweepSpec.sweep", "controller", head.get("controller", "antsm"),
            catalogue.controllers(case) if isinstance(case, str) else paper.controller_names())
        names = _param_names(case)
        chunk_size = v.check_int("SweepSpec.sweep", "chunk_size",
                                 head.get("chunk_size", DEFAULT_CHUNK_SIZE), lo=1)

        fixed = _param_table(data.get("fixed", {}), "fixed", names)
        fixed = {k: _normalise_value(k, val, "fixed") for k, val in fixed.items()}
        effects = _effects_table(data["effects"]) if "effects" in data else None

        grid_in, grid_fx = _effect_axes(data.get("grid", {}), "grid")
        grid_in = {**_param_table(grid_in, "grid", names), **grid_fx}
        grid = {}
        for key, values in grid_in.items():
            if not isinstance(values, list) or not values:
                raise _spec_error(f"SweepSpec.grid.{key} must be a non-empty list of values, "
                                  f"got {v.fmt(values)}", key)
            grid[key] = [_normalise_value(key, x, "grid") for x in values]
            _check_one_kind(key, grid[key], f"grid.{key}")

        random = None
        if "random" in data:
            r = _check_keys(data["random"], "random", _RANDOM_KEYS)
            samples = v.check_int("SweepSpec.random", "samples", r.get("samples", 0), lo=1)
            rseed = v.check_int("SweepSpec.random", "seed", r.get("seed", 0), lo=0)
            params, params_fx = _effect_axes(r.get("params", {}), "random.params")
            params = {**_param_table(params, "random.params", names), **params_fx}
            if not params:
                raise _spec_error("SweepSpec.random.params must name at least one parameter",
                                  "random")
            random = {"samples": samples, "seed": rseed,
                      "params": {k: _check_distribution(k, d) for k, d in params.items()}}

        mc = _monte_carlo_table(data, case)
        _check_effect_parts(effects, [k[len(_FX):] for k in (*grid, *(
            random["params"] if random else ())) if k.startswith(_FX)])

        seen = {}
        for where, names in (("fixed", fixed), ("grid", grid),
                             ("random.params", random["params"] if random else {})):
            for key in names:
                if key in seen:
                    raise _spec_error(f"SweepSpec: parameter {key!r} is given in both "
                                      f"[{seen[key]}] and [{where}]", key)
                seen[key] = where
        for draw in mc["draws"]:
            for key in _DRAW_COLUMNS.get(draw, ()):
                if key in seen:
                    raise _spec_error(
                        f"SweepSpec: parameter {key!r} is given in [{seen[key]}] and drawn by "
                        f"monte_carlo.draws = {draw!r}; remove one of them", key)
        plot = _check_keys(data.get("plot", {}), "plot", _PLOT_KEYS)
        metric = plot.get("metric", "rmse")
        if metric not in COMBINED_METRICS and metric not in metric_columns(_case_joints(case)):
            raise _spec_error(f"SweepSpec.plot.metric must be one of "
                              f"{', '.join(COMBINED_METRICS)} or a metric column such as "
                              f"'rmse_j1', got {v.fmt(metric)}", "metric")
        spec = cls(name=label, case=case, controller=controller, fixed=fixed, grid=grid,
                   random=random, monte_carlo=mc, chunk_size=chunk_size, plot_metric=metric,
                   effects=effects)
        # Bounded before any list of points or runs is built (a grid of ten lists of ten values
        # is 1e10 points).
        v.check_int("SweepSpec", "n_runs", spec.n_runs, lo=1, hi=MAX_RUNS)
        if check:
            spec._dry_run()
        return spec

    # -- what the spec runs --------------------------------------------------------------------
    def normalised(self) -> dict:
        """The part of the spec that decides the runs, as JSON-able data (hashed)."""
        out = {"format": SPEC_FORMAT, "case": self.case, "controller": self.controller,
               "fixed": self.fixed, "grid": self.grid, "random": self.random,
               "monte_carlo": self.monte_carlo}
        if self.effects is not None:  # only then: a spec without keeps its hash
            out["effects"] = self.effects
        return out

    @property
    def joints(self) -> int:
        """The joints of the case's arm (of the per-joint metric columns)."""
        return _case_joints(self.case)

    @property
    def hash(self) -> str:
        """SHA-256 of :meth:`normalised` (hex): equal for specs that run the same runs."""
        return _digest(self.normalised())

    @property
    def swept(self) -> tuple[str, ...]:
        """The parameters that vary between points: the grid's, then the random ones."""
        return tuple(self.grid) + tuple(self.random["params"] if self.random else ())

    def points(self) -> list[dict]:
        """The parameter points: grid product (parameters in sorted order, the first slowest)
        times random samples (drawn for the parameters in sorted order).

        The plan is canonical: it depends on the keys and values, never on the order the keys
        were written in, exactly as :attr:`hash` does; so reordering ``[grid]`` or
        ``[random.params]`` in the file resumes the very same runs.
        """
        keys = sorted(self.grid)
        grid_points = [dict(zip(keys, combo, strict=True))
                       for combo in itertools.product(*(self.grid[k] for k in keys))]
        if not self.random:
            return grid_points
        rng = np.random.default_rng(self.random["seed"])
        params = self.random["params"]
        samples = [{k: _sample(params[k], rng) for k in sorted(params)}
                   for _ in range(self.random["samples"])]
        return [{**g, **s} for g in grid_points for s in samples]

    def scenarios(self) -> list[dict]:
        """The Monte Carlo draws every point runs with (:func:`draw_scenarios`)."""
        mc = self.monte_carlo
        return draw_scenarios(mc["runs"], mc["seed"], draws=mc["draws"],
                              amplitude=mc["amplitude"], payload_spread=mc["payload_spread"],
                              m2=self.fixed.get("m2"))

    @property
    def n_runs(self) -> int:
        n_points = math.prod(len(x) for x in self.grid.values())
        if self.random:
            n_points *= self.random["samples"]
        return n_points * self.monte_carlo["runs"]

    def runs(self, start: int = 0, stop: int | None = None, *, _points=None,
             _scenarios=None) -> list[dict]:
        """The run specs of runs ``start`` to ``stop - 1`` (input of :func:`run_chunk`)."""
        stop = self.n_runs if stop is None else min(stop, self.n_runs)
        points = self.points() if _points is None else _points
        scenarios = self.scenarios() if _scenarios is None else _scenarios
        m = len(scenarios)
        out = []
        for r in range(start, stop):
            p, i = divmod(r, m)
            draw = dict(scenarios[i])
            seed = draw.pop("seed")
            overrides = {**self.fixed, **points[p], **draw}
            run = {"run": r, "point": p, "mc": i, "case": self.case,
                   "controller": self.controller, "seed": seed, "overrides": overrides}
            swept = {k[len(_FX):]: overrides.pop(k) for k in list(overrides)
                     if k.startswith(_FX)}
            if self.effects is not None or swept:
                run["effects"] = nested_effects({**(self.effects or {}), **swept})
            out.append(run)
        return out

    def _dry_run(self) -> None:
        first = self.runs(0, 1)[0]
        dt = first["overrides"].get("dt", 1e-3)
        probe = {**first["overrides"], "duration": 2 * dt if isinstance(dt, float) else 2e-3}
        if "effects" in first:
            # through the runner, which builds and checks the effects
            try:
                (row,) = run_chunk([{**first, "overrides": probe}])
            except (ParameterError, ParameterTypeError, ShapeError) as exc:
                row = {"status": "invalid", "message": str(exc)}
            if row["status"] == "invalid":
                raise _spec_error(f"SweepSpec: the first run is rejected: {row['message']}")
            return
        try:
            if isinstance(self.case, str):
                catalogue.load(self.case, self.controller, seed=first["seed"], **probe).run()
            else:
                paper.run(self.case, self.controller, seed=first["seed"], **probe)
        except (ParameterError, ParameterTypeError, ShapeError) as exc:
            raise _spec_error(f"SweepSpec: the first run is rejected: {exc}") from None


def load_spec(path) -> SweepSpec:
    """Read a sweep spec from a TOML file (format in the module docstring).

    Raises:
        ParameterError: the file is missing, is not UTF-8 TOML, is too large or too deeply
            nested, or the spec is invalid.
    """
    path = Path(path)
    return SweepSpec.from_dict(read_toml(path, "load_spec"), name=path.stem)


# -- Parquet store ------------------------------------------------------------------------------

def _import_pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise MissingDependency(
            "sweep results are stored as Parquet, which needs pyarrow; install it with: "
            "pip install 'tdcontrol[scale]'") from exc
    return pa, pq


_MANIFEST = "sweep.json"
_RUNS = "runs"


def _chunk_path(out: Path, c: int) -> Path:
    return out / _RUNS / f"chunk-{c:06d}.parquet"


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    _atomic.write_bytes(path, data)


def _arrow_type(pa, value):
    if isinstance(value, bool):
        return pa.bool_()
    if isinstance(value, int):
        return pa.int64()
    if isinstance(value, float):
        return pa.float64()
    if isinstance(value, str):
        return pa.string()
    if isinstance(value, list):
        return pa.list_(pa.float64())
    raise TypeError(f"no Parquet column type for {type(value).__name__}")  # pragma: no cover


def _rows_table(pa, rows: list[dict], metadata: dict | None = None):
    first = rows[0]
    # The per-joint metric columns, of any number of joints (a robot scenario's 7).
    metric = {k for k in first if any(k.startswith(m + "_j") and k[len(m) + 2:].isdigit()
                                      for m in COMBINED_METRICS)}
    fields = [pa.field(k, pa.float64() if k in metric else _arrow_type(pa, val))
              for k, val in first.items()]
    schema = pa.schema(fields, metadata=metadata)
    return pa.Table.from_pylist(rows, schema=schema)


def _write_chunk(pa, pq, path: Path, rows: list[dict], metadata: dict) -> None:
    table = _rows_table(pa, rows, metadata)
    with _atomic.atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_results(out):
    """All rows stored so far in the sweep directory ``out``, ordered by run index.

    Returns:
        A ``pyarrow.Table`` (``table.to_pylist()`` gives dicts, ``table_columns`` numpy arrays).

    Only chunks that pass :func:`tdcontrol.studies._sweep_store.scan_chunks` are read (a
    warning names the others), so no row appears twice and none comes from another sweep.

    Raises:
        ParameterError: ``out`` holds no sweep, or its ``sweep.json`` is not a manifest.
        MissingDependency: pyarrow is not installed.
    """
    pa, pq = _import_pyarrow()
    out = Path(out)
    if not (out / _MANIFEST).is_file():
        raise ParameterError(f"read_results: {out} holds no sweep (no {_MANIFEST})",
                             owner="read_results", name="out", value=str(out))
    meta = _read_manifest(out / _MANIFEST, "read_results")
    scan = scan_chunks(pq, out / _RUNS, spec_hash=meta["spec_hash"],
                       chunk_size=meta["chunk_size"], n_runs=meta["n_runs"])
    if scan.bad:
        warnings.warn(f"read_results: skipped chunk files of {out} that do not belong to its "
                      f"sweep or are damaged (a resumed sweep re-runs them): "
                      f"{scan.describe_bad()}", UserWarning, stacklevel=2)
    if not scan.good:
        return pa.table({})
    return pa.concat_tables([pq.read_table(scan.good[c]) for c in sorted(scan.good)])


def table_columns(table, names: Iterable[str] | None = None) -> dict:
    """Columns of a results table as numpy arrays (strings and lists as object arrays)."""
    names = table.column_names if names is None else list(names)
    out = {}
    for name in names:
        col = table.column(name).to_pylist()
        try:
            out[name] = np.array(col, dtype=float)
        except (TypeError, ValueError):
            out[name] = np.array(col, dtype=object)
    return out


# -- running a sweep ----------------------------------------------------------------------------

@dataclass(frozen=True)
class SweepReport:
    """What :func:`run_sweep` did.

    Attributes:
        out: the output directory. n_runs, n_chunks: size of the sweep.
        chunks_skipped: chunks found complete on disk (a resumed sweep).
        chunks_run: chunks executed by this call. runs_run: runs executed by this call.
        wall_time: seconds this call took. spec_hash: hash of the spec.
        chunks_rejected: ``(file name, reason)`` of the chunk files found unsound (damaged,
            foreign, of another chunk size), moved to ``runs/rejected/`` and re-run.
    """

    out: Path
    n_runs: int
    n_chunks: int
    chunks_skipped: int
    chunks_run: int
    runs_run: int
    wall_time: float
    spec_hash: str
    chunks_rejected: tuple = ()

    @property
    def runs_per_second(self) -> float:
        return self.runs_run / self.wall_time if self.wall_time > 0 else math.nan


def _version() -> str:
    return __version__


def _read_manifest(manifest: Path, owner: str) -> dict:
    """``sweep.json`` with its fields checked (spec hash, chunk size, number of runs)."""
    try:
        meta = json.loads(manifest.read_text(encoding="utf-8"))
        ok = (isinstance(meta, dict) and isinstance(meta.get("spec_hash"), str)
              and all(isinstance(meta.get(k), int) and not isinstance(meta.get(k), bool)
                      and meta[k] >= 1 for k in ("chunk_size", "n_runs")))
    except (ValueError, OSError):
        ok = False
    if not ok:
        raise ParameterError(f"{owner}: {manifest} is not a sweep manifest; choose another "
                             "output directory", owner=owner, name="out")
    return meta


def _recover_manifest(spec: SweepSpec, out: Path, chunk_size: int | None) -> None:
    """Rewrite a lost ``sweep.json`` from the chunks already written, so that their rows are
    kept (with the chunk size they were written with) rather than run again under another
    chunk size; refuse a directory whose chunks belong to another sweep."""
    pa, pq = _import_pyarrow()
    for path in sorted((out / _RUNS).glob("chunk-*.parquet")):
        try:
            meta = chunk_metadata(pq, path)
            size = int(meta["tdcontrol.chunk_size"])
        except Exception:  # noqa: BLE001 - a damaged chunk tells nothing; try the next
            continue
        if meta.get("tdcontrol.spec_hash") != spec.hash:
            raise ParameterError(
                f"run_sweep: {out} has no {_MANIFEST} but holds chunks of a different sweep "
                f"(spec hash {meta.get('tdcontrol.spec_hash', '')[:12]}, this spec "
                f"{spec.hash[:12]}); choose another output directory or delete it",
                owner="run_sweep", name="out", value=str(out))
        if chunk_size is not None and chunk_size != size:
            return  # the caller's explicit chunk size wins; these chunks are re-run
        _write_manifest(spec, out, size)
        return


def _write_manifest(spec: SweepSpec, out: Path, size: int) -> None:
    meta = {"format": "tdcontrol.studies.sweep", "format_version": SPEC_FORMAT,
            "tdcontrol_version": _version(),
            "name": spec.name, "spec_hash": spec.hash, "chunk_size": size,
            "n_runs": spec.n_runs, "plot_metric": spec.plot_metric,
            "spec": spec.normalised()}
    _atomic_write_bytes(out / _MANIFEST, json.dumps(meta, indent=2).encode())


def _prepare_out(spec: SweepSpec, out: Path, chunk_size: int | None) -> int:
    """Create or check ``out``; return the chunk size that the sweep uses."""
    out.mkdir(parents=True, exist_ok=True)
    (out / _RUNS).mkdir(exist_ok=True)
    manifest = out / _MANIFEST
    if not manifest.exists():
        _recover_manifest(spec, out, chunk_size)
    if manifest.exists():
        meta = _read_manifest(manifest, "run_sweep")
        old_hash, old_size = meta["spec_hash"], meta["chunk_size"]
        if old_hash != spec.hash:
            raise ParameterError(
                f"run_sweep: {out} holds a different sweep (spec hash {old_hash[:12]}, this "
                f"spec {spec.hash[:12]}); choose another output directory or delete it",
                owner="run_sweep", name="out", value=str(out))
        if meta.get("tdcontrol_version") != _version():
            warnings.warn(f"resuming the sweep in {out}, started with tdcontrol "
                          f"{meta.get('tdcontrol_version')}, under tdcontrol {_version()}: "
                          "its rows come from both versions", UserWarning, stacklevel=3)
        if chunk_size is not None and chunk_size != old_size:
            raise ParameterError(
                f"run_sweep.chunk_size must be {old_size} to resume the sweep in {out} "
                f"(its chunks hold {old_size} runs), got {chunk_size}",
                owner="run_sweep", name="chunk_size", value=chunk_size)
        size = old_size
    else:
        size = spec.chunk_size if chunk_size is None else chunk_size
        _write_manifest(spec, out, size)
    # Temporary files of a chunk that was being written when the process died.
    for stale in (out / _RUNS).glob(".chunk-*.tmp"):
        stale.unlink(missing_ok=True)
    return size


def run_sweep(spec: SweepSpec, out, *, chunk_size: int | None = None,
              scheduler: str | None = None, n_workers: int | None = None, client=None,
              progress: bool = False, stream=None,
              on_chunk: Callable[[int, list], None] | None = None) -> SweepReport:
    """Run (or resume) a sweep, writing one Parquet file per chunk into ``out/runs``.

    Args:
        spec: the sweep (:func:`load_spec`).
        out: output directory; a rerun with the same spec resumes there.
        chunk_size: runs per chunk (default the spec's, or the one a resumed sweep used).
        scheduler: ``tcp://HOST:PORT`` of a Dask scheduler to run the chunks on.
        n_workers: run on a local Dask cluster of that many worker processes.
        client: run on the cluster of an existing ``distributed.Client``.
        progress: draw a progress bar (runs done, runs per second, time left) on ``stream``
            (default standard error).
        on_chunk: called as ``on_chunk(chunk_index, rows)`` after each chunk file is written.

    With none of ``scheduler``, ``n_workers``, ``client`` the chunks run in this process
    (Dask is not imported). Whatever runs them, the rows are the same, bit for bit.

    Returns:
        A :class:`SweepReport`.

    Raises:
        ParameterError: ``out`` holds another sweep or a resumed sweep's chunk size differs.
        MissingDependency: pyarrow (or Dask, when asked for) is not installed.
    """
    from . import distributed

    if not isinstance(spec, SweepSpec):
        raise ParameterTypeError(f"run_sweep.spec must be a SweepSpec, got "
                                 f"{type(spec).__name__}", owner="run_sweep", name="spec")
    if chunk_size is not None:
        chunk_size = v.check_int("run_sweep", "chunk_size", chunk_size, lo=1)
    if scheduler is not None:
        distributed.check_scheduler(scheduler)
    if n_workers is not None:
        v.check_int("run_sweep", "n_workers", n_workers, lo=1)
    pa, pq = _import_pyarrow()
    t0 = time.perf_counter()
    out = Path(out)
    size = _prepare_out(spec, out, chunk_size)
    n_runs = spec.n_runs
    n_chunks = math.ceil(n_runs / size)
    # A chunk counts as done only if its file is sound, not merely present.
    scan = scan_chunks(pq, out / _RUNS, spec_hash=spec.hash, chunk_size=size, n_runs=n_runs)
    if scan.bad:
        # Kept aside, not deleted: a foreign file may be someone's data.
        aside = out / _RUNS / "rejected"
        aside.mkdir(exist_ok=True)
        for name, _ in scan.bad:
            target = aside / name
            k = 1
            while target.exists():
                target = aside / f"{name}.{k}"
                k += 1
            os.replace(out / _RUNS / name, target)
        warnings.warn(f"run_sweep: re-running the chunks of {out} whose files are damaged or "
                      f"foreign (moved to {aside}): {scan.describe_bad()}", UserWarning,
                      stacklevel=2)
    todo = [c for c in range(n_chunks) if c not in scan.good]
    skipped = n_chunks - len(todo)
    points, scenarios = spec.points(), spec.scenarios()
    prefix = f"tdcontrol-sweep-{spec.hash[:16]}-"

    def tasks():
        for c in todo:
            yield (f"{prefix}{c:06d}",
                   spec.runs(c * size, (c + 1) * size, _points=points,
                                  _scenarios=scenarios))

    done_runs = n_runs - sum(min(size, n_runs - c * size) for c in todo)
    bar = ProgressBar(stream, enabled=progress, tty_only=False)
    bar("sweep", done_runs, n_runs, spec.name)
    metadata = {"tdcontrol.spec_hash": spec.hash, "tdcontrol.chunk_size": str(size)}
    runs_run = chunks_run = 0
    try:
        for key, rows in distributed.map_chunks(run_chunk, tasks(), scheduler=scheduler,
                                                n_workers=n_workers, client=client):
            c = int(key[len(prefix):])
            _write_chunk(pa, pq, _chunk_path(out, c), rows,
                         {**metadata, "tdcontrol.chunk": str(c)})
            runs_run += len(rows)
            chunks_run += 1
            bar("sweep", done_runs + runs_run, n_runs, spec.name)
            if on_chunk is not None:
                on_chunk(c, rows)
    finally:
        bar.close()
    return SweepReport(out=out, n_runs=n_runs, n_chunks=n_chunks, chunks_skipped=skipped,
                       chunks_run=chunks_run, runs_run=runs_run,
                       wall_time=time.perf_counter() - t0, spec_hash=spec.hash,
                       chunks_rejected=scan.bad)


# -- plots --------------------------------------------------------------------------------------
# The figures are drawn by tdcontrol.plotting, imported here only when a plot is asked for, so
# that running a sweep never imports matplotlib.

def plot_metric(columns: Mapping, metric: str, param: str, path, *, title: str = "") -> Path:
    """``metric`` against one parameter: every run as a dot, the median per value as a line
    (:func:`tdcontrol.plotting.metric_figure`).

    Args:
        columns: results as column -> array (:func:`table_columns`).
        metric: a combined metric or a column name. param: a parameter column.
        path: the PNG to write.
        title: the plot's title; default ``"<metric> against <param>"``.

    Returns:
        The path written.
    """
    from .. import plotting

    fig = plotting.metric_figure(columns[param], combined_metric(columns, metric), param,
                                 metric, title=title)
    return plotting.save_figure(fig, Path(path), formats=("png",))[0]


def plot_heatmap(columns: Mapping, metric: str, x_param: str, y_param: str, path, *,
                 title: str = "") -> Path:
    """Mean of ``metric`` over the runs of each cell of two parameters (distinct values, or
    quantile bins when a parameter takes many values); cells with a run that did not finish
    are hatched (:func:`tdcontrol.plotting.heatmap_figure`).

    Args:
        columns: results as column -> array (:func:`table_columns`).
        metric: a combined metric or a column name. x_param, y_param: parameter columns.
        path: the PNG to write.
        title: the plot's title; default ``"mean <metric> over <x_param> and <y_param>"``.

    Returns:
        The path written.
    """
    from .. import plotting

    fig = plotting.heatmap_figure(columns[x_param], columns[y_param],
                                  combined_metric(columns, metric), x_param, y_param, metric,
                                  title=title)
    return plotting.save_figure(fig, Path(path), formats=("png",))[0]


def plot_sweep(out, *, metric: str | None = None, max_pairs: int = 6) -> list[Path]:
    """The plots of a sweep directory: ``metric`` against each swept parameter, and heatmaps
    over the first ``max_pairs`` pairs of swept parameters, into ``out/plots``.

    Args:
        out: the sweep directory. metric: default the spec's ``[plot] metric``.

    Returns:
        The paths written.
    """
    out = Path(out)
    meta = json.loads((out / _MANIFEST).read_text())
    spec = meta["spec"]
    swept = list(spec["grid"]) + list((spec.get("random") or {}).get("params", {}))
    drawn = [c for d in spec["monte_carlo"]["draws"] for c in _DRAW_COLUMNS.get(d, ())]
    table = read_results(out)
    if table.num_rows == 0:
        return []
    numeric = [p for p in swept + drawn if not isinstance(table.column(p)[0].as_py(), str | list
                                                          | bool)]
    metric = metric or meta.get("plot_metric") or "rmse"
    cols = table_columns(table, numeric + [c for c in table.column_names
                                           if c.startswith(metric)])
    paths = []
    for p in numeric:
        paths.append(plot_metric(cols, metric, p, out / "plots" / f"{metric}-vs-{p}.png",
                                 title=f"{meta['name']}: {metric} against {p}"))
    swept_numeric = [p for p in swept if p in numeric]
    for a, b in list(itertools.combinations(swept_numeric, 2))[:max_pairs]:
        paths.append(plot_heatmap(cols, metric, a, b, out / "plots" / f"{metric}-{a}-{b}.png",
                                  title=f"{meta['name']}: mean {metric}"))
    return paths
