"""The robustness study (``tdcontrol robustness``): every law against a ladder of each effect
of a real drive train, and where each law breaks.

>>> from tdcontrol.studies.robustness import robustness
>>> study = robustness()                                   # the two-link arm, every law
>>> study.breaking_level("tdc", "latency")                 # 4 (samples), or None
>>> doc = study.to_dict()                                  # the --json document
>>> paths = study.write("tdcontrol-robustness-two-link")   # csv, md, png, json

**Set-up.** On the two-link arm (``robot="two-link"``): the paper's case 1 (its quintic
reference ``paper.trajectory(1)``, the disturbance ``tau_d = sin(pi t)`` N m, the paper's
controllers and gains, 1 kHz, RK4 at 10 substeps), shortened to :data:`DEFAULT_DURATION`
seconds. On a robot of the catalogue (``"panda"``, ``"ur5"``, ``"iiwa"``, MuJoCo): the robot's
joint-space scenario (:mod:`tdcontrol.cases.scenarios`: ``panda-payload`` for the Panda) with
its gains, ``M_bar``, friction and disturbance, but without its payload and its measurement
noise (they are ladders here). The model-based laws (``computed-torque``, ``pd-gravity``,
``pd-ndob``) are handed the plant's own nominal model: exact at the ideal level, and blind to
every effect (they know neither the added friction nor the payload).

**Ladders** (:data:`EFFECTS`; the first level of each is the ideal plant, then increasing
sizes; :func:`ladders` gives a robot's, with units):

* ``friction``: Stribeck friction with stiction added to every joint
  (:class:`~tdcontrol.simulation.effects.Stribeck`): breakaway torque ``Fs``, Coulomb level
  ``Fc = Fs / 2``, Stribeck velocity 0.05 rad/s, on top of the plant's own friction. Two-link:
  ``Fs`` = 1, 2, 5, 10, 20 N m (its gravity torque at the shoulder is about 18 N m); a robot:
  ``Fs`` as a fraction of each joint's torque limit, 0.005 to 0.1.
* ``quantisation``: an encoder of ``N`` counts per revolution on every joint,
  ``N`` = 2^20 down to 2^10 (a step of 6e-6 to 6.1e-3 rad).
* ``lag``: a first-order current loop of bandwidth ``omega_a`` = 2000 down to 50 rad/s
  (time constant 0.5 to 20 ms).
* ``latency``: the measurement arrives ``d`` = 1 to 5 samples late (``measurement_delay``).
* ``noise``: Gaussian position noise of ``sigma`` = 1e-5 to 3.16e-3 rad per sample (the last is
  the paper's case 2), variant B: through the finite differences, as an encoder-only robot
  sees it.
* ``payload``: a point mass at the end effector from t = 0, unknown to every law. Two-link: at
  the tip of link 2 (its tip mass is 1 kg), 0.25 to 4 kg; a robot: at the flange, 0.5 to 5 kg
  (the Panda's rated payload is 3 kg).

**Metrics**, per law and level: the tracking RMSE over the whole run [rad] (the RMS over the
joints of each joint's RMSE), the share of the samples at which some joint sat at its torque
limit (None on the two-link arm, which has none) and the torque's total variation, summed over
the joints [N m] (the chattering index, :func:`tdcontrol.metrics.torque_total_variation`).

**Breaking.** A law breaks at the first level whose RMSE exceeds :data:`THRESHOLD` (10) times
its own ideal RMSE, or whose run diverged (:func:`breaking_index`). The rule is relative: a law
whose ideal error is large breaks later than an accurate one that ends up with a smaller error,
so the winners (:meth:`RobustnessStudy.winners`) compare the absolute RMSE: the lowest among
the laws still unbroken at the harshest level where any law is, and the lowest at the harshest
level among all laws whose run completed.

**Effects a plant refuses.** Plants that step themselves (MuJoCo) refuse the plant effects
(``friction``, ``quantisation``, ``lag``) until they support them; such an effect is recorded
as not run, with the reason, rather than failing the study. Latency, noise and payload run on
every plant.

The two-link payload ladder runs as one :func:`~tdcontrol.simulation.batch.simulate_batch` per
law (the plants differ in their parameters only); every other level is one
:func:`~tdcontrol.simulate` run, the ideal level being exactly the plain run of the set-up.
"""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from .._version import __version__
from ..cases import paper
from ..controllers import registry
from ..errors import ParameterError
from ..metrics import rmse as _rmse_per_joint
from ..metrics import torque_total_variation
from ..plants.robots import ARMS, TWO_LINK
from ..signals import MeasurementNoise
from ..simulation import simulate
from ..simulation.effects import PlantEffects, Stribeck
from . import documents
from .report_blocks import _fig, _h, _p, _table, _ul, blocks_to_markdown

__all__ = ["EFFECTS", "THRESHOLD", "DEFAULT_DURATION", "TIE_TOLERANCE", "NOISE_VARIANT",
           "Ladder", "Cell", "RobustnessStudy", "ladders", "default_controllers",
           "breaking_index", "robustness", "report_section", "break_text", "winner_lines",
           "CSV_COLUMNS", "FORMAT"]

#: The effects, in the order of the tables and the figure.
EFFECTS = ("friction", "quantisation", "lag", "latency", "noise", "payload")
#: A law breaks at the first level whose RMSE exceeds this many times its ideal RMSE.
THRESHOLD = 10.0
#: Default simulated time per run [s]: the paper's case 1 to just after its first reversal
#: (t = 3 s), and the first two segments of a robot scenario.
DEFAULT_DURATION = 5.0
#: Two RMSEs within this relative distance of the best are a tie.
TIE_TOLERANCE = 0.05
#: The noise placement of the ``noise`` ladder: through the finite differences.
NOISE_VARIANT = "B"
#: The Stribeck friction's Coulomb share ``Fc / Fs`` and Stribeck velocity [rad/s].
STRIBECK_COULOMB_SHARE = 0.5
STRIBECK_VELOCITY = 0.05
#: The ``format`` of the JSON document.
FORMAT = "tdcontrol.robustness"
#: Columns of ``robustness.csv``, one row per law x effect x level.
CSV_COLUMNS = ("robot", "controller", "effect", "parameter", "level_index", "level", "unit",
               "status", "rmse_rad", "ratio_to_ideal", "broken", "saturation",
               "torque_tv_Nm", "message")


@dataclass(frozen=True)
class Ladder:
    """One effect's ladder: the ideal level first, then increasing sizes.

    Attributes:
        effect: its name, one of :data:`EFFECTS`.
        parameter: what the levels set (``"Fs"``, ``"encoder_counts"``...).
        unit: the levels' unit (``"N m"``, ``"counts/rev"``...).
        levels: the values, ``levels[0]`` the ideal one (None: the effect is off).
        description: what the ladder does to the plant, one sentence.
    """

    effect: str
    parameter: str
    unit: str
    levels: tuple
    description: str

    def label(self, i: int) -> str:
        """Level ``i`` as the tables and the figure show it (``"ideal"`` for level 0)."""
        x = self.levels[i]
        if i == 0:
            return "ideal"
        if self.effect == "quantisation":
            k = math.log2(x)
            return f"2^{k:g}" if k == round(k) else f"{x:g}"
        return f"{x:g}"

    def with_unit(self, i: int) -> str:
        """Level ``i`` with its unit (``"2 N m"``, ``"1 sample"``, ``"ideal"``)."""
        if i == 0:
            return "ideal"
        unit = "sample" if self.unit == "samples" and self.levels[i] == 1 else self.unit
        return f"{self.label(i)} {unit}"

    def to_dict(self) -> dict:
        return {"parameter": self.parameter, "unit": self.unit, "levels": list(self.levels),
                "labels": [self.label(i) for i in range(len(self.levels))],
                "description": self.description}


_STRIBECK_TEXT = (f"Stribeck friction with stiction on every joint, on top of the plant's own: "
                  f"breakaway torque Fs, Coulomb level Fc = {STRIBECK_COULOMB_SHARE:g} Fs, "
                  f"Stribeck velocity {STRIBECK_VELOCITY:g} rad/s")
_COMMON = {
    "quantisation": Ladder(
        "quantisation", "encoder_counts", "counts/rev",
        (None, 2**20, 2**18, 2**16, 2**14, 2**12, 2**10),
        "an encoder of N counts per revolution on every joint: the controller sees the "
        "position rounded to 2 pi / N rad (6.0e-6 rad at 2^20, 6.1e-3 rad at 2^10)"),
    "lag": Ladder(
        "lag", "actuator_bandwidth", "rad/s", (None, 2000.0, 1000.0, 500.0, 200.0, 100.0, 50.0),
        "a first-order current loop of bandwidth omega_a between the command and the joint "
        "torque (time constant 1 / omega_a: 0.5 ms at 2000 rad/s, 20 ms at 50 rad/s)"),
    "latency": Ladder(
        "latency", "measurement_delay", "samples", (0, 1, 2, 3, 4, 5),
        "the controller sees the measurement of d samples before (1 sample = 1 ms)"),
    "noise": Ladder(
        "noise", "noise_sigma", "rad", (0.0, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3.16e-3),
        "Gaussian position-measurement noise of standard deviation sigma per sample, "
        f"variant {NOISE_VARIANT} (through the finite differences, as an encoder-only robot "
        "sees it); 3.16e-3 rad is the paper's case 2"),
}
_TWO_LINK = {
    "friction": Ladder("friction", "Fs", "N m", (0.0, 1.0, 2.0, 5.0, 10.0, 20.0),
                       _STRIBECK_TEXT + " (the arm's own: Fv = 5 N m s/rad, Fc = 5 N m)"),
    "payload": Ladder("payload", "payload", "kg", (0.0, 0.25, 0.5, 1.0, 2.0, 4.0),
                      "a point mass at the tip of link 2 (whose own tip mass is 1 kg) from "
                      "t = 0, unknown to every law"),
}
_ROBOT = {
    "friction": Ladder("friction", "Fs / tau_lim", "x tau_lim",
                       (0.0, 0.005, 0.01, 0.02, 0.05, 0.1),
                       _STRIBECK_TEXT + ", Fs a fraction of each joint's torque limit (the "
                       "scenario's own Coulomb friction is 0.01 tau_lim)"),
    "payload": Ladder("payload", "payload_mass", "kg", (0.0, 0.5, 1.0, 2.0, 3.0, 5.0),
                      "a point mass at the flange from t = 0, unknown to every law (the "
                      "Panda's rated payload is 3 kg)"),
}


def ladders(robot: str = TWO_LINK) -> dict[str, Ladder]:
    """The default ladders of ``robot`` (``"two-link"`` or an arm of the catalogue), by
    effect, in the order of :data:`EFFECTS`."""
    robot = v.check_choice("robustness", "robot", robot, ARMS)
    own = _TWO_LINK if robot == TWO_LINK else _ROBOT
    return {e: own.get(e) or _COMMON[e] for e in EFFECTS}


def default_controllers() -> tuple[str, ...]:
    """Every joint-space law of the registry, the comparison baselines and the user's own
    included, in the registry's order."""
    return registry.names(space="joint", comparison=None)


def breaking_index(rmse: Sequence, threshold: float = THRESHOLD) -> int | None:
    """The level at which a law breaks, from its RMSE at each level of a ladder (the ideal
    level first): the first level whose RMSE exceeds ``threshold`` times the ideal one, or
    whose run diverged (None, NaN or infinite); 0 when the ideal run itself diverged; None when
    the law holds on every level.

    >>> breaking_index([1e-3, 2e-3, 1.2e-2, 5e-3])
    2
    >>> breaking_index([1e-3, 9e-3, None]), breaking_index([1e-3, 1e-2])
    (2, None)
    """
    values = [None if x is None or not math.isfinite(float(x)) else float(x) for x in rmse]
    if not values or values[0] is None:
        return 0
    for i, x in enumerate(values[1:], start=1):
        if x is None or x > threshold * values[0]:
            return i
    return None


@dataclass(frozen=True)
class Cell:
    """One run of the study: a law at one level of one ladder.

    Attributes:
        status: ``"ok"``, ``"diverged"`` or ``"not run"`` (the plant refused the effect).
        rmse: tracking RMSE over the joints [rad] (None unless ok).
        rmse_per_joint: per joint [rad] (None unless ok).
        saturation: share of the samples at which some joint sat at its torque limit (None
            without a torque limit, or unless ok).
        torque_tv: the torque's total variation summed over the joints [N m] (None unless ok).
        message: why it diverged or was not run ("" when ok).
    """

    status: str
    rmse: float | None = None
    rmse_per_joint: tuple | None = None
    saturation: float | None = None
    torque_tv: float | None = None
    message: str = ""

    def to_dict(self) -> dict:
        return {"status": self.status, "rmse_rad": self.rmse,
                "rmse_per_joint_rad": None if self.rmse_per_joint is None
                else list(self.rmse_per_joint),
                "saturation": self.saturation, "torque_tv_Nm": self.torque_tv,
                "message": self.message}


def _rms(values) -> float:
    return math.sqrt(sum(x * x for x in values) / len(values))


def _cell(result, torque_limit) -> Cell:
    """The metrics of a run (a :class:`~tdcontrol.simulation.Result`)."""
    if not result.ok:
        return Cell("diverged", message=result.message)
    per_joint = tuple(float(x) for x in _rmse_per_joint(result))
    sat = None
    if torque_limit is not None and np.any(np.isfinite(torque_limit)):
        # As tdcontrol.metrics.saturation_fraction, for any joint at once: the controller
        # clips to exactly the limit, a relative tolerance absorbs rounding.
        at = np.abs(result.tau) >= np.asarray(torque_limit, dtype=float) * (1.0 - 1e-9)
        sat = float(np.mean(np.any(at, axis=1))) if at.size else 0.0
    return Cell("ok", _rms(per_joint), per_joint, sat,
                float(np.sum(torque_total_variation(result))))


def _batch_cells(batch) -> list[Cell]:
    """The metrics of every run of a :class:`~tdcontrol.simulation.BatchResult` (a plant
    without torque limit)."""
    out = []
    for r in range(batch.n_runs):
        if batch.status[r] != "ok":
            out.append(Cell("diverged", message=batch.message[r]))
            continue
        per_joint = tuple(float(x) for x in batch.rmse[r])
        out.append(Cell("ok", _rms(per_joint), per_joint, None,
                        float(np.sum(batch.tau_total_variation[r]))))
    return out


# -- the plants the study runs on ------------------------------------------------------------

def _effects(effect: str, value, torque_limit) -> PlantEffects | None:
    """The :class:`PlantEffects` of a level of the friction, quantisation or lag ladder."""
    if effect == "friction":
        if torque_limit is None:
            fs = value
        else:  # a fraction of each joint's limit (none on a joint without one)
            lim = np.asarray(torque_limit, dtype=float)
            fs = value * np.where(np.isfinite(lim), lim, 0.0)
        return PlantEffects(stribeck=Stribeck(Fs=fs, Fc=STRIBECK_COULOMB_SHARE * fs,
                                              vs=STRIBECK_VELOCITY))
    if effect == "quantisation":
        return PlantEffects(encoder_counts=int(value))
    return PlantEffects(actuator_bandwidth=float(value))


def _refused(exc: ParameterError) -> bool:
    """Whether ``exc`` is a plant (or loop) refusing plant effects."""
    return getattr(exc, "name", "") == "effects"


class _TwoLinkRig:
    """The paper's arm on case 1's reference and disturbance, shortened."""

    robot = TWO_LINK
    scenario = None
    torque_limit = None

    def __init__(self, duration: float, seed: int, batch: bool = True):
        self.duration, self.seed, self.batch = duration, seed, batch
        base = paper.build_run(1, "tdc", duration=duration, seed=seed, owner="robustness")
        self.settings = base.settings
        self.dt = base.settings.dt
        self.n = 2
        self.full_duration = paper.case_settings(1)["duration"]
        self.setup = {
            "plant": "the paper's two-link arm (section 4.1), which has no torque limit (no "
                     "law saturates; the torque TV shows what its actuator would have to do)",
            "trajectory": "the paper's case 1: quintic segments through 0, 30, -30, 30, 0 deg",
            "disturbance": "tau_d = sin(pi t) N m on both joints (the paper's)",
            "controllers": "the paper's gains (section 4.2); classical TDC kp = 100 s^-2, "
                           "kd = 20 s^-1; the baselines' defaults at 1 ms",
            "models": "the model-based laws get the ideal arm's exact model (no payload, no "
                      "added friction)",
        }

    def _case(self, law: str, **arm):
        return paper.build_run(1, law, duration=self.duration, seed=self.seed,
                               owner="robustness", **arm)

    def run(self, law: str, effect: str | None, value) -> Cell:
        """One run of ``law``: the ideal plant (``effect`` None) or one level of a ladder."""
        cr = self._case(law, **({"payload": float(value)} if effect == "payload" else {}))
        s = cr.settings
        kwargs = {}
        if effect in ("friction", "quantisation", "lag"):
            kwargs["effects"] = _effects(effect, value, None)
        elif effect == "latency":
            kwargs["measurement_delay"] = int(value)
        elif effect == "noise":
            kwargs["noise"] = MeasurementNoise(float(value), NOISE_VARIANT)
        result = simulate(cr.plant, cr.controller, cr.trajectory, duration=s.duration, dt=s.dt,
                          substeps=s.substeps, disturbance=cr.disturbance, seed=s.seed,
                          velocity=s.velocity, **kwargs)
        return _cell(result, None)

    def run_ladder(self, law: str, effect: str, values: Sequence) -> list[Cell]:
        """The levels ``values`` (not the ideal one) of one ladder; the payload ladder as one
        batch (its runs differ in the plant's parameters only)."""
        if effect != "payload" or len(values) < 2 or not self.batch:
            return [self.run(law, effect, x) for x in values]
        from ..simulation.batch import simulate_batch

        cr = self._case(law)
        s = cr.settings
        plants = [paper.arm(payload=float(x)) for x in values]
        batch = simulate_batch(plants, cr.controller, cr.trajectory, duration=s.duration,
                               dt=s.dt, substeps=s.substeps, disturbance=cr.disturbance,
                               seed=s.seed, velocity=s.velocity)
        return _batch_cells(batch)


class _ScenarioRig:
    """A robot's joint-space scenario without its payload and its noise (MuJoCo), each run by
    :func:`tdcontrol.cases.scenarios.run_scenario` with the level's overrides or effects;
    ``M_bar`` is chosen once (:func:`~tdcontrol.cases.scenarios.scenario_M_bar`, on the
    nominal model) and handed to every law that takes one."""

    def __init__(self, robot: str, duration: float, seed: int):
        from ..cases import scenarios as S
        from ..plants import robots

        self._S = S
        self.robot = robot
        names = [n for n in S.available()
                 if isinstance(S.info(n), S.ScenarioSpec) and S.info(n).robot == robot]
        self.scenario = names[0]
        self.spec = S.info(self.scenario)
        self.full_duration = self.spec.duration
        self.duration, self.seed = duration, seed
        self.base = {"duration": duration, "seed": seed, "payload_mass": 0.0,
                     "payload_time": 0.0, "noise_sigma": 0.0}
        self.M_bar = S.scenario_M_bar(self.scenario, **self.base)["M_bar"]
        self.torque_limit = robots.load(robot).torque_limit
        self.dt = S.scenario_settings(self.scenario, **self.base).dt
        self.n = len(self.M_bar)
        self.setup = {
            "plant": f"{self.spec.robot} (MuJoCo), the scenario {self.scenario} without its "
                     "payload and its noise; torque limits of the robot description",
            "trajectory": f"the scenario's quintic segments through {len(self.spec.times)} "
                          "via points",
            "disturbance": "tau_d = 0.01 tau_lim sin(pi t) per joint (the scenario's)",
            "controllers": "the scenario's gains (the paper's rescaled) and M_bar "
                           "(suggest_M_bar on the nominal model)",
            "models": "the model-based laws get the nominal model (no payload, no added "
                      "friction)",
        }

    def run(self, law: str, effect: str | None, value) -> Cell:
        overrides, effects = dict(self.base), None
        if effect == "payload":
            overrides["payload_mass"] = float(value)
        elif effect == "latency":
            overrides["measurement_delay"] = int(value)
        elif effect == "noise":
            overrides.update(noise_sigma=float(value), noise_variant=NOISE_VARIANT)
        elif effect is not None:
            effects = _effects(effect, value, self.torque_limit)
        if "M_bar" in registry.parameters(law):
            overrides["M_bar"] = self.M_bar
        result = self._S.run_scenario(self.scenario, law, effects=effects, **overrides)
        return _cell(result, self.torque_limit)

    def run_ladder(self, law: str, effect: str, values: Sequence) -> list[Cell]:
        return [self.run(law, effect, x) for x in values]


# -- the study -------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class RobustnessStudy:
    """A finished robustness study (:func:`robustness`).

    Attributes:
        robot: ``"two-link"`` or an arm of the catalogue. scenario: the robot's scenario
            (None on the two-link arm).
        controllers: the laws, in table order. ladders: ``{effect: Ladder}`` run.
        cells: ``{law: {effect: (Cell, ...)}}``, one per level of the ladder, the ideal run
            first (the same run for every effect).
        duration: simulated time per run [s]. dt: sample period [s]. threshold: the breaking
            factor. seed: the noise seed. setup: what the runs are, in words.
        wall_time: seconds the study took.
    """

    robot: str
    scenario: str | None
    controllers: tuple
    ladders: dict
    cells: dict
    duration: float
    dt: float
    threshold: float = THRESHOLD
    seed: int = 0
    setup: dict = field(default_factory=dict)
    wall_time: float = 0.0

    # -- reading the numbers -------------------------------------------------------------------
    def rmse(self, law: str, effect: str) -> list:
        """The RMSE [rad] of ``law`` at each level of ``effect``'s ladder (None where the run
        diverged or was not run)."""
        return [c.rmse for c in self.cells[law][effect]]

    def not_run(self, law: str, effect: str) -> str | None:
        """Why ``effect`` was not run with ``law`` (None when it was)."""
        cells = self.cells[law][effect]
        refused = [c for c in cells[1:] if c.status == "not run"]
        return refused[0].message if refused else None

    def breaking(self, law: str, effect: str) -> int | None:
        """The index of the level at which ``law`` breaks on ``effect`` (:func:`breaking_index`
        over the levels that ran), None when it holds everywhere or the effect was not run."""
        cells = self.cells[law][effect]
        if cells[0].status == "ok" and self.not_run(law, effect) is not None:
            return None
        return breaking_index([c.rmse for c in cells], self.threshold)

    def breaking_level(self, law: str, effect: str):
        """The level value at which ``law`` breaks on ``effect`` (None if it never does; the
        ideal value when its ideal run diverged)."""
        i = self.breaking(law, effect)
        return None if i is None else self.ladders[effect].levels[i]

    def survives(self, law: str, effect: str, i: int) -> bool:
        """Whether ``law`` has not broken on ``effect`` by level ``i``."""
        if self.not_run(law, effect) is not None:
            return False
        b = self.breaking(law, effect)
        return b is None or b > i

    def winners(self) -> dict:
        """Which law wins where, per effect run by some law: ``{effect: {"level_index",
        "level", "winner", "rmse_rad", "tv_ratio", "saturation", "ties", "survivors",
        "model_free_winner", "model_free_rmse_rad", "lowest", "lowest_rmse_rad",
        "never_break"}}``. ``winner`` has the lowest RMSE among the laws unbroken at the
        harshest level where any law is unbroken (``level_index``), ``tv_ratio`` its torque
        total variation there over its ideal one, ``saturation`` its share of the samples at a
        torque limit there (None without a limit), ``ties`` the others within
        :data:`TIE_TOLERANCE` of it, ``model_free_winner`` the best of the model-free laws
        among them (None when none is unbroken there); ``lowest`` has the lowest RMSE at the
        ladder's harshest level among every law whose run completed there, broken or not;
        ``never_break`` lists the laws that hold on the whole ladder."""
        out = {}
        for effect, ladder in self.ladders.items():
            ran = [c for c in self.controllers if self.not_run(c, effect) is None]
            if not ran:
                continue
            n_levels = len(ladder.levels)
            harshest = next((i for i in range(n_levels - 1, -1, -1)
                             if any(self.survives(c, effect, i) for c in ran)), None)
            rec = {"level_index": harshest, "level": None, "winner": None, "rmse_rad": None,
                   "tv_ratio": None, "saturation": None, "ties": [], "survivors": [],
                   "model_free_winner": None, "model_free_rmse_rad": None, "lowest": None,
                   "lowest_rmse_rad": None,
                   "never_break": [c for c in ran if self.breaking(c, effect) is None]}
            if harshest is not None:
                alive = [c for c in ran if self.survives(c, effect, harshest)]
                ranked = sorted(alive, key=lambda c: self.cells[c][effect][harshest].rmse)
                best = self.cells[ranked[0]][effect][harshest].rmse
                cells = self.cells[ranked[0]][effect]
                tv = cells[harshest].torque_tv
                free = [c for c in ranked if not _model_based(c)]
                rec.update(level=ladder.levels[harshest], winner=ranked[0], rmse_rad=best,
                           tv_ratio=tv / cells[0].torque_tv if tv and cells[0].torque_tv
                           else None, saturation=cells[harshest].saturation,
                           survivors=ranked,
                           ties=[c for c in ranked[1:]
                                 if self.cells[c][effect][harshest].rmse
                                 <= best * (1.0 + TIE_TOLERANCE)])
                if free:
                    rec.update(model_free_winner=free[0],
                               model_free_rmse_rad=self.cells[free[0]][effect][harshest].rmse)
            done = [c for c in ran if self.cells[c][effect][-1].status == "ok"]
            if done:
                low = min(done, key=lambda c: self.cells[c][effect][-1].rmse)
                rec.update(lowest=low, lowest_rmse_rad=self.cells[low][effect][-1].rmse)
            out[effect] = rec
        return out

    # -- documents -----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The study as one JSON-able document (the ``--json`` document and
        ``robustness.json``): the set-up, the ladders with their units, and per law and effect
        the levels, the RMSE [rad] at each level, the breaking level (null if none) and the
        other metrics; then the winners per effect."""
        results = {}
        for law in self.controllers:
            results[law] = {}
            for effect, ladder in self.ladders.items():
                cells = self.cells[law][effect]
                ideal = cells[0].rmse
                b = self.breaking(law, effect)
                results[law][effect] = {
                    "levels": list(ladder.levels), "unit": ladder.unit,
                    "parameter": ladder.parameter,
                    "rmse_rad": [c.rmse for c in cells],
                    "ratio_to_ideal": [None if c.rmse is None or not ideal else c.rmse / ideal
                                       for c in cells],
                    "status": [c.status for c in cells],
                    "saturation": [c.saturation for c in cells],
                    "torque_tv_Nm": [c.torque_tv for c in cells],
                    "rmse_per_joint_rad": [None if c.rmse_per_joint is None
                                           else list(c.rmse_per_joint) for c in cells],
                    "breaking_level": None if b is None else ladder.levels[b],
                    "breaking_index": b,
                    "not_run": self.not_run(law, effect),
                    "messages": [c.message for c in cells],
                }
        return {
            "format": FORMAT, "tdcontrol_version": __version__, "robot": self.robot,
            "scenario": self.scenario, "duration_s": self.duration, "dt_s": self.dt,
            "seed": self.seed, "threshold": self.threshold,
            "rule": f"a law breaks at the first level whose RMSE exceeds {self.threshold:g} "
                    "times its ideal RMSE, or whose run diverged",
            "setup": dict(self.setup), "controllers": list(self.controllers),
            "roles": {c: registry.info(c).description for c in self.controllers
                      if c in registry.REGISTRY},
            "model_based": [c for c in self.controllers if _model_based(c)],
            "effects": {e: ladder.to_dict() for e, ladder in self.ladders.items()},
            "results": results, "winners": self.winners(), "wall_time_s": self.wall_time,
        }

    @classmethod
    def from_dict(cls, doc: Mapping) -> RobustnessStudy:
        """The study of a :meth:`to_dict` document (``robustness.json`` read back), to write
        its tables and figure again."""
        if not isinstance(doc, Mapping) or doc.get("format") != FORMAT:
            raise ParameterError(f"RobustnessStudy.from_dict: not a {FORMAT} document",
                                 owner="RobustnessStudy", name="doc")
        lad = {e: Ladder(e, x["parameter"], x["unit"], tuple(x["levels"]), x["description"])
               for e, x in doc["effects"].items()}
        cells = {}
        for law, per_effect in doc["results"].items():
            cells[law] = {}
            for effect, rec in per_effect.items():
                cells[law][effect] = tuple(
                    Cell(rec["status"][i], rec["rmse_rad"][i],
                         None if rec["rmse_per_joint_rad"][i] is None
                         else tuple(rec["rmse_per_joint_rad"][i]),
                         rec["saturation"][i], rec["torque_tv_Nm"][i], rec["messages"][i])
                    for i in range(len(rec["levels"])))
        return cls(robot=doc["robot"], scenario=doc["scenario"],
                   controllers=tuple(doc["controllers"]), ladders=lad, cells=cells,
                   duration=doc["duration_s"], dt=doc["dt_s"], threshold=doc["threshold"],
                   seed=doc["seed"], setup=dict(doc["setup"]),
                   wall_time=doc.get("wall_time_s", 0.0))

    def csv_rows(self) -> list[dict]:
        """One row per law x effect x level (:data:`CSV_COLUMNS`)."""
        return _csv_rows(self.to_dict())

    def markdown(self, figure: str | None = "robustness.png") -> str:
        """``robustness.md``: a title and :func:`report_section`, the figure linked as
        ``figure``."""
        doc = self.to_dict()
        blocks = [_h(1, f"Robustness study: {_robot_title(doc)}")]
        blocks += report_section(doc, None if figure is None else (figure, None), level=2,
                                 title=False)
        return blocks_to_markdown(blocks)

    def figure(self):
        """The study's figure (:func:`tdcontrol.plotting.robustness.robustness_figure`)."""
        from ..plotting.robustness import robustness_figure

        return robustness_figure(self.to_dict())

    def write(self, out, *, formats: Sequence[str] = ("png",)) -> dict:
        """Write ``robustness.csv``, ``robustness.md``, ``robustness.json`` and the figure
        (``robustness.png``, and the other ``formats``) into ``out`` (created).

        Returns:
            ``{"csv", "md", "json": path, "figures": [paths], "png": bytes or None}``.
        """
        from ..plotting import save_figure

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        doc = self.to_dict()
        paths = {"csv": out / "robustness.csv", "md": out / "robustness.md",
                 "json": out / "robustness.json"}
        _atomic.write_text(paths["csv"], _csv_text(_csv_rows(doc)))
        _atomic.write_text(paths["json"], documents.dump_json(_jsonable(doc)))
        fig = self.figure()
        paths["figures"] = save_figure(fig, out / "robustness", formats)
        shown = next((p for p in paths["figures"] if p.suffix == ".png"), paths["figures"][0])
        paths["png"] = shown.read_bytes() if shown.suffix == ".png" else None
        blocks = [_h(1, f"Robustness study: {_robot_title(doc)}")]
        blocks += report_section(doc, (shown.name, None), level=2, title=False)
        _atomic.write_text(paths["md"], blocks_to_markdown(blocks))
        return paths


def _model_based(name: str) -> bool:
    return name in registry.REGISTRY and registry.is_model_based(name)


def _jsonable(value):
    """``value`` with NaN and infinities as None (strict JSON), tuples as lists."""
    if isinstance(value, dict):
        return {str(k): _jsonable(x) for k, x in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(x) for x in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _csv_rows(doc: Mapping) -> list[dict]:
    rows = []
    for law, per_effect in doc["results"].items():
        for effect, rec in per_effect.items():
            b = rec["breaking_index"]
            for i, level in enumerate(rec["levels"]):
                rows.append({
                    "robot": doc["robot"], "controller": law, "effect": effect,
                    "parameter": rec["parameter"], "level_index": i,
                    "level": "" if level is None else level, "unit": rec["unit"],
                    "status": rec["status"][i], "rmse_rad": _csv_num(rec["rmse_rad"][i]),
                    "ratio_to_ideal": _csv_num(rec["ratio_to_ideal"][i]),
                    "broken": "" if rec["not_run"] else int(b is not None and i >= b),
                    "saturation": _csv_num(rec["saturation"][i]),
                    "torque_tv_Nm": _csv_num(rec["torque_tv_Nm"][i]),
                    "message": rec["messages"][i]})
    return rows


def _csv_num(x) -> str:
    return "" if x is None else repr(float(x))


def _csv_text(rows) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


# -- running it ------------------------------------------------------------------------------

Progress = Callable[[str, int, int, str], None]


def _check_levels(own: str, robot_ladders: dict, levels: Mapping | None) -> dict:
    """The ladders with the levels of ``levels`` (``{effect: non-ideal sizes}``) in place of
    the defaults."""
    if levels is None:
        return robot_ladders
    if not isinstance(levels, Mapping):
        v.reject(own, "levels", "be a mapping effect -> sizes", levels)
    out = dict(robot_ladders)
    for effect, sizes in levels.items():
        v.check_choice(own, "levels", effect, EFFECTS)
        if isinstance(sizes, str) or not isinstance(sizes, Sequence | np.ndarray) \
                or len(sizes) == 0:
            raise ParameterError(f"{own}.levels[{effect!r}] must be a non-empty sequence of "
                                 f"sizes, got {v.fmt(sizes)}", owner=own, name="levels",
                                 value=sizes)
        name = f"levels[{effect!r}]"
        checked = []
        for x in sizes:
            if effect in ("quantisation", "latency"):
                hi = 1000 if effect == "latency" else None
                checked.append(v.check_int(own, name, x, lo=1, hi=hi))
            else:
                checked.append(v.check_number(own, name, x, lo=0.0, lo_open=True))
        old = robot_ladders[effect]
        out[effect] = Ladder(effect, old.parameter, old.unit, (old.levels[0], *checked),
                             old.description)
    return out


def _names(own: str, name: str, given, allowed: Sequence[str]) -> tuple[str, ...]:
    if given is None:
        return tuple(allowed)
    if isinstance(given, str):
        given = [given]
    out = tuple(dict.fromkeys(v.check_choice(own, name, x, allowed) for x in given))
    if not out:
        raise ParameterError(f"{own}.{name} must name at least one of {', '.join(allowed)}, "
                             "got none", owner=own, name=name, value=given)
    return out


def robustness(robot: str = TWO_LINK, *, controllers: Sequence[str] | None = None,
               effects: Sequence[str] | None = None, duration: float | None = None,
               levels: Mapping | None = None, seed: int = 0, threshold: float = THRESHOLD,
               batch: bool = True, progress: Progress | None = None) -> RobustnessStudy:
    """Run every law of ``controllers`` against the ladder of every effect of ``effects``.

    Args:
        robot: ``"two-link"`` (the paper's case 1) or an arm of the catalogue (``"panda"``,
            ``"ur5"``, ``"iiwa"``: its joint-space scenario; needs the extra ``robots``).
        controllers: laws by registry name (default :func:`default_controllers`).
        effects: names of :data:`EFFECTS` (default all).
        duration: simulated time per run [s] (default :data:`DEFAULT_DURATION`), at most the
            case's or the scenario's length.
        levels: ``{effect: sizes}``: the non-ideal levels of a ladder in place of the default
            ones (the ideal level is always first), in the ladder's unit
            (:func:`ladders`).
        seed: the seed of the measurement noise.
        threshold: a law breaks where its RMSE exceeds this many times its ideal one (> 1).
        batch: run the two-link payload ladder as one parallel batch per law (False: run by
            run, the same numbers to rounding; it leaves numba's thread pool unstarted, so
            that a study can fork worker processes afterwards, as ``reproduce`` does).
        progress: ``progress("simulate", done, total, label)`` after each run.

    Returns:
        A :class:`RobustnessStudy`. A run that diverges is a broken level, not an error; an
        effect the plant refuses is recorded as not run.

    Raises:
        ParameterError: an unknown robot, law or effect, a bad level or duration.
        MissingDependency: a robot of the catalogue without MuJoCo or its description.
    """
    own = "robustness"
    robot = v.check_choice(own, "robot", robot, ARMS)
    laws = _names(own, "controllers", controllers, default_controllers())
    chosen = _names(own, "effects", effects, EFFECTS)
    threshold = v.check_number(own, "threshold", threshold, lo=1.0, lo_open=True)
    seed = v.check_int(own, "seed", seed, lo=0)
    lad = _check_levels(own, ladders(robot), levels)
    lad = {e: lad[e] for e in EFFECTS if e in chosen}
    dur = DEFAULT_DURATION if duration is None else duration
    dur = v.check_number(own, "duration", dur, lo=0.0, lo_open=True)
    start = time.perf_counter()
    if robot == TWO_LINK:
        full = paper.case_settings(1)["duration"]
        if dur > full:
            raise ParameterError(f"{own}.duration must be at most case 1's {full:g} s, got "
                                 f"{dur:g}", owner=own, name="duration", value=duration)
        rig = _TwoLinkRig(dur, seed, batch=bool(batch))
    else:
        from ..cases import scenarios

        full = _robot_length(scenarios, robot)
        if dur > full:
            raise ParameterError(f"{own}.duration must be at most the {robot} scenario's "
                                 f"{full:g} s, got {dur:g}", owner=own, name="duration",
                                 value=duration)
        rig = _ScenarioRig(robot, dur, seed)
    total = len(laws) * (1 + sum(len(ladder.levels) - 1 for ladder in lad.values()))
    done = 0
    cells = {}
    for law in laws:
        ideal = rig.run(law, None, None)
        done += 1
        if progress is not None:
            progress("simulate", done, total, f"{law} ideal")
        cells[law] = {}
        for effect, ladder in lad.items():
            values = ladder.levels[1:]
            try:
                row = rig.run_ladder(law, effect, values)
            except ParameterError as exc:
                if not _refused(exc):
                    raise
                row = [Cell("not run", message=" ".join(str(exc).split()))] * len(values)
            cells[law][effect] = (ideal, *row)
            done += len(values)
            if progress is not None:
                progress("simulate", done, total, f"{law} {effect}")
    return RobustnessStudy(robot=robot, scenario=rig.scenario, controllers=laws, ladders=lad,
                           cells=cells, duration=float(dur), dt=float(rig.dt),
                           threshold=threshold, seed=seed, setup=dict(rig.setup),
                           wall_time=time.perf_counter() - start)


def _robot_length(scenarios, robot: str) -> float:
    return next(scenarios.info(n).duration for n in scenarios.available()
                if isinstance(scenarios.info(n), scenarios.ScenarioSpec)
                and scenarios.info(n).robot == robot)


# -- the report section ----------------------------------------------------------------------

def _robot_title(doc: Mapping) -> str:
    if doc["robot"] == TWO_LINK:
        return "the paper's two-link arm, case 1"
    return f"{doc['robot']} ({doc['scenario']} without payload and noise)"


def _rmse_text(x) -> str:
    if x is None:
        return "n/a"
    return f"{x:.2e}" if x < 1e-3 or x >= 10 else f"{x:.3g}"


def _ladder(doc: Mapping, effect: str) -> Ladder:
    e = doc["effects"][effect]
    return Ladder(effect, e["parameter"], e["unit"], tuple(e["levels"]), e["description"])


def break_text(doc: Mapping, law: str, effect: str) -> str:
    rec = doc["results"][law][effect]
    ladder = _ladder(doc, effect)
    if rec["not_run"]:
        return "not run"
    b = rec["breaking_index"]
    if b is None:
        return f"holds to {ladder.with_unit(len(ladder.levels) - 1)}"
    if b == 0:
        return "ideal run diverged"
    how = " (diverged)" if rec["status"][b] == "diverged" else ""
    return f"{ladder.with_unit(b)}{how}"


def winner_lines(doc: Mapping) -> list[str]:
    lines = []
    for effect, w in doc["winners"].items():
        ladder = _ladder(doc, effect)
        if w["winner"] is None:
            lines.append(f"**{effect}**: every law breaks at once (its ideal run diverged).")
            continue
        where = ladder.with_unit(w["level_index"])
        harshest = w["level_index"] == len(ladder.levels) - 1
        text = (f"**{effect}**: at {where}, "
                + ("the harshest level, " if harshest
                   else "the harshest level at which any law holds, ")
                + f"{w['winner']} has the lowest RMSE of the laws that hold, "
                  f"{_rmse_text(w['rmse_rad'])} rad")
        if w["ties"]:
            text += (f", tied within {TIE_TOLERANCE:.0%} with " + ", ".join(w["ties"]))
        costs = []
        if w["level_index"] and w.get("tv_ratio") is not None:
            costs.append(f"its torque TV {w['tv_ratio']:.3g} x its ideal one")
        if w.get("saturation") is not None and w["saturation"] >= 0.005:
            costs.append(f"at a torque limit in {w['saturation']:.0%} of the samples")
        if costs:
            text += " (" + ", ".join(costs) + ")"
        others = [c for c in w["survivors"] if c != w["winner"]]
        text += "." if others or not harshest else " (the only one that holds)."
        free = w.get("model_free_winner")
        if free is not None and free != w["winner"]:
            text += (f" Of the model-free laws, {free} is best there "
                     f"({_rmse_text(w['model_free_rmse_rad'])} rad).")
        elif free is None and w["winner"] in doc["model_based"]:
            text += " No model-free law holds there."
        if w["never_break"]:
            text += " Never break: " + ", ".join(w["never_break"]) + "."
        else:
            text += " Every law breaks somewhere on the ladder."
        if w["lowest"] is not None and w["lowest"] != w["winner"]:
            top = ladder.with_unit(len(ladder.levels) - 1)
            text += (f" In absolute terms {w['lowest']} tracks best at {top} "
                     f"({_rmse_text(w['lowest_rmse_rad'])} rad) although it counts as broken: "
                     "the rule is relative to each law's own ideal RMSE.")
        lines.append(text)
    return lines


def report_section(doc: Mapping, figure: tuple | None = None, *, level: int = 2,
                   title: bool = True) -> list:
    """The robustness section of a report, as report blocks
    (:mod:`tdcontrol.studies.report_blocks`), from a :meth:`RobustnessStudy.to_dict`
    document: the set-up and the ladders with their units, where each law breaks, which law
    wins where, the figure (``(relative path, PNG bytes or None)``) and the RMSE of every law
    at every level.

    Args:
        doc: the study's document. figure: the figure to show, or None.
        level: the heading level of the section (its subsections one below).
        title: start with the section's heading (False: the caller has its own).
    """
    laws = doc["controllers"]
    effects = list(doc["effects"])
    sub = level + 1
    blocks = [_h(level, f"Robustness to plant effects: {_robot_title(doc)}")] if title else []
    s = doc["setup"]
    models = [c for c in laws if c in doc["model_based"]]
    blocks.append(_p(
        f"Every law ({', '.join(laws)}) runs {doc['duration_s']:g} s on "
        f"{s.get('plant', doc['robot'])}; {s.get('trajectory', '')}; "
        f"{s.get('disturbance', '')}; {s.get('controllers', '')}. "
        + (f"The model-based laws ({', '.join(models)}) are handed the plant's own nominal "
           "model: exact at the ideal level, blind to every effect. " if models else "")
        + f"RMSE is over the whole run and all joints [rad]. A law **breaks** at the first "
          f"level whose RMSE exceeds {doc['threshold']:g} times its own ideal RMSE, or whose "
          "run diverged."))
    items = []
    for effect in effects:
        ladder = _ladder(doc, effect)
        sizes = ", ".join(ladder.label(i) for i in range(1, len(ladder.levels)))
        items.append(f"`{effect}` ({ladder.parameter} [{ladder.unit}]: {sizes}): "
                     f"{ladder.description}.")
    blocks.append(_ul(items))
    blocks.append(_h(sub, "Where each law breaks"))
    rows = [[law, *[break_text(doc, law, e) for e in effects]] for law in laws]
    blocks.append(_table(["controller", *effects], rows,
                         f"the first level at which the RMSE exceeds {doc['threshold']:g} x "
                         "the law's ideal RMSE; holds: never on the ladder"))
    refused = sorted({(e, doc["results"][law][e]["not_run"]) for law in laws for e in effects
                      if doc["results"][law][e]["not_run"]})
    if refused:
        blocks.append(_p("Not run on this plant: " + "; ".join(
            f"`{e}` ({reason})" for e, reason in refused) + "."))
    blocks.append(_h(sub, "Which law wins where"))
    blocks.append(_ul(winner_lines(doc)))
    if figure is not None:
        blocks.append(_fig(figure[0], figure[1],
                           "RMSE (log scale) and torque total variation against the size of "
                           "each effect; a ring marks the level where a law breaks, a cross a "
                           "diverged run (drawn at the top of the panel)."))
    blocks.append(_h(sub, "RMSE at every level"))
    for effect in effects:
        ladder = _ladder(doc, effect)
        head = ["controller", *[ladder.label(i) for i in range(len(ladder.levels))],
                "TV at the last level / ideal"]
        rows = []
        for law in laws:
            rec = doc["results"][law][effect]
            b = rec["breaking_index"]
            cells = []
            for i, x in enumerate(rec["rmse_rad"]):
                status = rec["status"][i]
                if status == "not run":
                    cells.append("—")
                elif status == "diverged":
                    cells.append("diverged")
                else:
                    sat = rec["saturation"][i]
                    cells.append(_rmse_text(x) + (" *" if b is not None and i >= b else "")
                                 + (f" (sat {sat:.0%})" if sat is not None and sat >= 0.005
                                    else ""))
            tv = rec["torque_tv_Nm"]
            ratio = (f"{tv[-1] / tv[0]:.3g}" if tv[-1] is not None and tv[0] else "n/a")
            rows.append([law, *cells, ratio])
        limited = any(x is not None for law in laws
                      for x in doc["results"][law][effect]["saturation"])
        blocks.append(_table(head, rows,
                             f"{effect}, {ladder.parameter} [{ladder.unit}]: RMSE [rad]; "
                             "* broken; — not run"
                             + ("; sat: the share of the samples at which some joint sat at "
                                "its torque limit (from 1 %)" if limited else "")))
    return blocks
