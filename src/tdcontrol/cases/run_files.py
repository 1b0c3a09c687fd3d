"""Run files: one simulation described in TOML, turned into the objects that run it.

A run file names the plant, the controller and its parameters, the reference trajectory, the
disturbance, the measurement noise and the run settings. Every table is optional when ``case``
names one of the paper's cases (its settings are then the defaults); without ``case`` the
``[trajectory]`` table and ``controller.name`` are required. Units are SI and angles are in
radians unless a key ends in ``_deg``.

.. code-block:: toml

    case = 1                 # start from the paper's case 1 (1, 2 or 3); optional
    label = "heavy-payload"  # names the output files; default "case1-antsm" or "antsm"

    [run]
    duration = 15.0          # [s]; default: the case's, or the trajectory's end
    dt = 1e-3                # control sample period [s]
    substeps = 10            # RK4 steps per sample
    seed = 0                 # noise seed
    velocity = "difference"  # or "measured" (a clean velocity sensor)
    windows = [[1.0, 3.0], [6.2, 9.2]]   # RMSE and zoom windows [s]; default: the case's

    [controller]
    name = "antsm"           # tdc, ntsm, cntsm, antsm, computed-torque
    eta = 30.0               # any constructor parameter, scalar or per joint
    M_bar = [0.05, 0.06]
    # [controller.gains.tdc], [controller.gains.antsm], ...: gains per law, taken for the law
    # named (a design's run file has every law's, so --controller switches without editing)

    [plant]
    kind = "two-link"        # the paper's arm; its parameters l1, l2, m1, m2, g, Fv, Fc,
    payload = 0.5            # payload [kg] from payload_time [s] on
    payload_time = 5.0

    # or a MuJoCo model (extra "robots"), loaded by MujocoPlant.from_file:
    # kind = "mujoco"
    # file = "arm.xml"       # MJCF or URDF, relative to the run file
    # joints = "actuated"    # or "all", or a list of joint names
    # timestep = "model"     # or "substeps" (the engine steps dt / substeps)
    # also: lock, integrator, torque_limit, contacts, joint_limits, damping, frictionloss, home

    [plant.effects]          # plant effects (tdcontrol.PlantEffects, docs/plant-effects.md)
    encoder_counts = 4096    # [counts/rev]
    actuator_bandwidth = 2000.0   # [rad/s]
    stribeck = {Fs = 6.0, Fc = 5.0, vs = 0.05}   # also lugre = {...}, torque_ripple = {...}

    # or a robot of the catalogue (tdcontrol.plants.robots.load):
    # kind = "robot"
    # name = "panda"         # panda, ur5, iiwa; options of MujocoPlant as above

    [trajectory]             # replaces the case's reference entirely
    kind = "quintic"         # quintic, piecewise-linear, sinusoid, sampled (or the class names)
    times = [0.0, 3.0, 7.0]
    points_deg = [[0, 0], [30, 30], [-30, -30]]   # or points = ... in [rad]

    [disturbance]            # sine (amplitude [N m], frequency [Hz], phase [rad]),
    kind = "sine"            # step (time [s], value [N m]), sum (parts = [{...}, ...]), none
    amplitude = 2.0

    [noise]                  # position-measurement noise
    sigma = 3.16e-3          # [rad]; or power [rad^2 s] with sample_time [s] (default dt)
    variant = "B"            # "A" or "B", see tdcontrol.signals

Merging with a case: ``[run]``, ``[controller]`` (same name), ``[plant]`` and ``[noise]``
override single keys of the case's settings; ``[disturbance]`` without ``kind`` overrides keys
of the case's disturbance, with a ``kind`` it replaces it; ``[trajectory]`` always replaces it.

>>> from tdcontrol import config
>>> cfg = config.from_document({"case": 1, "controller": {"name": "ntsm", "rho2": 4.0}})
>>> result = cfg.run()

Unknown keys are rejected with the closest valid one suggested; values are checked by the
constructors they go to, so a wrong type or range fails with the constructor's message.

**Task-space cases.** ``case = "case1-cartesian"`` or ``case = "panda-circle"`` (a name of
:data:`TASK_CASES`) runs that case of the catalogue (:func:`tdcontrol.cases.load`) with a
task-space controller; :meth:`TaskRunConfig.run` is its :meth:`~tdcontrol.cases.Case.run`, bit
for bit. The tables give the case's overrides: ``[controller]`` the name (one of the case's
controllers, default ``"antsm"``) and the gains and task options (``damping`` [m],
``posture_kp``, ``posture_kd``, ``orientation``, ``M_bar``...; on ``panda-circle`` also the gain
rule's ``error_scale``, ``time_scale``, ``bounds_margin`` and the nominal model's
``mass_scale``, ``friction_scale``), ``[run]`` ``duration``, ``dt``, ``substeps``, ``seed``,
``velocity`` (and the delays on ``panda-circle``), ``[plant]`` the arm's parameters
(``case1-cartesian``: ``l1 ... Fc``, ``payload``, ``payload_time``; ``panda-circle``:
``payload_mass``, ``payload_time``, ``payload_offset``, ``Fv``, ``Fc``), ``[disturbance]``
``amplitude``, ``frequency``, ``phase``, ``[noise]`` ``sigma``, ``variant``
(``case1-cartesian``), ``[trajectory]`` the circle's ``radius`` [m] and ``frequency`` [Hz]
(``panda-circle``; the Cartesian reference is otherwise the case's). A key that does not apply
to the case and controller is refused by name, with the valid ones. :func:`task_document` writes
the run file of a task-space :class:`~tdcontrol.cases.Case`.

.. code-block:: toml

    case = "panda-circle"
    [controller]
    name = "antsm"
    damping = 0.02
    [run]
    duration = 2.0
"""

from __future__ import annotations

import inspect
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _toml as tomllib
from .. import _validate as v
from .. import trajectories
from .._toml import read_toml
from ..controllers import registry
from ..errors import ParameterError, ParameterTypeError
from ..plants.two_link import TwoLinkArm
from ..signals import (
    NOISE_VARIANTS,
    MeasurementNoise,
    SineDisturbance,
    StepDisturbance,
    SumDisturbance,
)
from ..simulation import VELOCITY_SOURCES, Result, RunInfo, simulate
from ..simulation.closed_loop import DELAY_NAMES, check_delay
from ..simulation.effects import PlantEffects
from ..trajectories import Trajectory
from . import paper

__all__ = [
    "RunConfig",
    "TaskRunConfig",
    "TASK_CASES",
    "task_tables",
    "task_document",
    "SECTIONS",
    "CONTROLLERS",
    "TRAJECTORY_KINDS",
    "DISTURBANCE_KINDS",
    "load_document",
    "parse_value",
    "set_value",
    "from_document",
    "from_file",
    "read_trajectory",
    "dumps",
]

SECTIONS = ("run", "controller", "plant", "trajectory", "disturbance", "noise")
_TOP_KEYS = ("case", "label", *SECTIONS)
_RUN_KEYS = ("duration", "dt", "substeps", "seed", "velocity", "windows", *DELAY_NAMES)
#: Controller names of run files and the classes they build.
CONTROLLERS = registry.CONTROLLERS
_PLANTS = ("two-link", "mujoco", "robot")
#: Keys of a ``kind = "mujoco"`` plant table (arguments of MujocoPlant.from_file).
_MUJOCO_KEYS = ("file", "joints", "lock", "integrator", "timestep", "torque_limit",
                "contacts", "joint_limits", "damping", "frictionloss", "home", "name", "flange")
_ARM_KEYS = tuple(inspect.signature(TwoLinkArm).parameters)
#: Short names of the trajectory kinds (the class names are accepted too).
TRAJECTORY_KINDS = {"quintic": "QuinticViaPoints", "piecewise-linear": "PiecewiseLinear",
                    "sinusoid": "Sinusoid", "sampled": "SampledTrajectory"}
#: Arguments that may be given in degrees (``<name>_deg``), per trajectory class.
_DEGREE_ARGS = {"QuinticViaPoints": ("points",), "PiecewiseLinear": ("points",),
                "Sinusoid": ("amplitude", "offset", "phase"),
                "SampledTrajectory": ("q", "dq", "ddq")}
DISTURBANCE_KINDS = {"sine": ("amplitude", "frequency", "phase"), "step": ("time", "value"),
                     "sum": ("parts",), "none": ()}
_NOISE_KEYS = ("sigma", "power", "sample_time", "variant")
#: Flat names of :func:`tdcontrol.paper.run` accepted by :func:`set_value` as bare keys.
_ALIASES = {"noise_variant": ("noise", "variant"), "noise_sigma": ("noise", "sigma"),
            "disturbance_amplitude": ("disturbance", "amplitude"),
            "disturbance_frequency": ("disturbance", "frequency"),
            "disturbance_phase": ("disturbance", "phase")}
_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.+-]*")


_reject = v.reject  # the standard "<owner>.<name> must ..." message

#: The task-space cases of the catalogue a run file names by ``case = "<name>"``
#: (``tdcontrol.cases.available(tag="task-space")``).
TASK_CASES = ("case1-cartesian", "panda-circle")
# Run-file key -> override of the task-space cases, per table (those the case takes apply).
_TASK_RUN = {k: k for k in ("duration", "dt", "substeps", "seed", "velocity", *DELAY_NAMES)}
_TASK_NOISE = {"sigma": "noise_sigma", "variant": "noise_variant"}
_TASK_DISTURBANCE = {"amplitude": "disturbance_amplitude",
                     "frequency": "disturbance_frequency", "phase": "disturbance_phase"}
_TASK_TRAJECTORY = {"radius": "radius", "frequency": "frequency"}
_NO_TABLE = {"trajectory": "its Cartesian reference is the case's",
             "noise": "it runs without measurement noise"}
_TASK_PLANT = {"case1-cartesian": (*paper.ARM_PARAMS, "payload", "payload_time"),
               "panda-circle": ("payload_mass", "payload_time", "payload_offset", "Fv", "Fc")}


def _table(owner: str, name: str, value) -> dict:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        _reject(owner, name, "be a table", value, ParameterTypeError)
    return dict(value)


def _controller_keys(name: str) -> tuple:
    """The keys of a ``[controller]`` table: the registry's parameters of ``name``, the
    bad-measurement policy and, for the model-based baseline, its ``model`` table."""
    model = ("model",) if registry.is_model_based(name) else ()
    return ("name", *registry.parameters(name), "on_bad_measurement", *model)


@dataclass(frozen=True)
class RunConfig:
    """Everything one simulation needs, built from a run file by :func:`from_document`.

    Attributes:
        plant, controller, trajectory, disturbance, noise: the objects handed to
            :func:`tdcontrol.simulate`; ``disturbance`` and ``noise`` may be None.
        duration, dt: [s]. substeps: RK4 steps per sample. seed: noise seed.
        velocity: ``"difference"`` or ``"measured"``.
        measurement_delay, actuation_delay: loop delays [samples] (``[run]`` keys, default 0).
        effects: the ``[plant.effects]`` table's :class:`~tdcontrol.PlantEffects`, or None.
        case: the paper case the file starts from, or None.
        windows: ``((t0, t1), ...)`` [s] for the windowed RMSE and the zoom figure.
        label: the name of the run in file names.
        document: the run file as given (after command-line overrides).
    """

    plant: TwoLinkArm
    controller: object
    trajectory: Trajectory
    disturbance: object
    noise: MeasurementNoise | None
    duration: float
    dt: float
    substeps: int
    seed: int | None
    velocity: str
    case: int | None
    windows: tuple
    label: str
    document: dict = field(default_factory=dict)
    measurement_delay: int = 0
    actuation_delay: int = 0
    effects: PlantEffects | None = None

    def run(self, *, progress=None) -> Result:
        """Simulate; the result's :class:`~tdcontrol.simulation.RunInfo` records ``case``,
        ``noise_variant`` and ``label``. ``progress``: ``progress(done, total)`` [samples]
        (see :func:`tdcontrol.simulate`), or None."""
        info = RunInfo(case=self.case,
                       noise_variant=None if self.noise is None else self.noise.variant,
                       label=self.label)
        return simulate(self.plant, self.controller, self.trajectory, duration=self.duration,
                        dt=self.dt, substeps=self.substeps, disturbance=self.disturbance,
                        noise=self.noise, seed=self.seed, velocity=self.velocity,
                        measurement_delay=self.measurement_delay,
                        actuation_delay=self.actuation_delay, info=info, progress=progress,
                        effects=self.effects)


@dataclass(frozen=True)
class TaskRunConfig:
    """A run file of a task-space case (``case = "case1-cartesian"`` or ``"panda-circle"``),
    built by :func:`from_document`: the catalogue's case with its controller and overrides.

    Attributes:
        case: the catalogue name (one of :data:`TASK_CASES`).
        controller: the controller's name (one of the case's controllers).
        overrides: read-only: the keyword arguments of the case's run (gains by their paper
            names, the run's, the arm's, the circle's).
        label: the name of the run in file names (default ``"<case>-<controller>"``).
        document: the run file as given (after command-line overrides).
    """

    case: str
    controller: str
    overrides: Mapping
    label: str
    document: dict = field(default_factory=dict)

    def load(self):
        """The :class:`~tdcontrol.cases.Case` this run file describes
        (:func:`tdcontrol.cases.load`)."""
        from . import catalogue

        return catalogue.load(self.case, self.controller, **self.overrides)

    @property
    def duration(self) -> float:
        """Simulated time [s]: the file's, or the case's."""
        return self.load().settings.duration

    def run(self, *, progress=None) -> Result:
        """Simulate: :meth:`Case.run <tdcontrol.cases.Case.run>` of :meth:`load`, the result
        of :func:`tdcontrol.cases.task_space.run_cartesian` or ``run_panda_circle`` with the
        same arguments, bit for bit. ``progress``: ``progress(done, total)`` [samples] on
        ``panda-circle`` (the two-link case runs without), or None."""
        case = self.load()
        extra = {"progress": progress} if progress is not None and "robot" in case.tags else {}
        return case.run(**extra)


def task_tables(case: str, controller: str) -> dict[str, dict[str, str]]:
    """The keys a run file of the task-space ``case`` with ``controller`` takes, per table:
    ``{table: {key: the case's override}}`` (module docstring).

    Raises:
        ParameterError: an unknown case or a controller the case does not run.
    """
    from . import catalogue, scenarios, task_space

    case = v.check_choice("", "case", case, TASK_CASES)
    controller = v.check_choice("controller", "name", controller, catalogue.controllers(case))
    if case == "case1-cartesian":
        ordered = task_space.cartesian_overrides(controller)
    else:
        law = task_space.JOINT_VARIANTS.get(controller, controller)
        gains = scenarios.CONTROLLER_PARAMETERS
        every = set().union(*gains.values(), *map(registry.parameters, registry.CONTROLLERS))
        others = every - set(gains[law])
        ordered = tuple(k for k in task_space.PANDA_CIRCLE_OVERRIDES if k not in others)
    allowed = set(ordered)
    tables = {table: {key: name for key, name in mapping.items() if name in allowed}
              for table, mapping in (("run", _TASK_RUN), ("noise", _TASK_NOISE),
                                     ("disturbance", _TASK_DISTURBANCE))}
    tables["trajectory"] = {k: o for k, o in _TASK_TRAJECTORY.items()
                            if o in allowed and case == "panda-circle"}
    tables["plant"] = {k: k for k in _TASK_PLANT[case] if k in allowed}
    used = {name for mapping in tables.values() for name in mapping.values()}
    tables["controller"] = {k: k for k in ordered if k not in used}
    return {table: tables[table] for table in ("controller", "run", "plant", "trajectory",
                                               "disturbance", "noise")}


def _task_config(doc: dict) -> TaskRunConfig:
    """:func:`from_document` of a run file whose ``case`` names a task-space case."""
    from . import catalogue

    case = doc["case"]
    if case not in TASK_CASES:
        hint = v.closest(case, TASK_CASES)
        _reject("", "case", "be 1, 2 or 3 (a paper case) or the name of a task-space case ("
                + ", ".join(map(repr, TASK_CASES)) + ")"
                + (f" (did you mean {hint!r}?)" if hint else ""), case)
    laws = catalogue.controllers(case)
    ctrl = _table("", "controller", doc.get("controller"))
    name = v.check_choice("controller", "name", ctrl.pop("name", "antsm"), laws)
    # [controller.gains.<law>] as in joint space; the keys of [controller] itself win.
    per_law = _table("controller", "gains", ctrl.pop("gains", None))
    v.check_no_unknown("controller.gains", per_law, laws, what="law")
    tables = task_tables(case, name)
    own = _table("controller.gains", name, per_law.get(name))
    v.check_no_unknown(f"controller.gains.{name}", own, tables["controller"], what="key")
    given = {"controller": {**own, **ctrl}}
    for table in SECTIONS:
        if table != "controller":
            given[table] = _table("", table, doc.get(table))
    overrides = {}
    for table, values in given.items():
        allowed = tables[table]
        if values and not allowed:
            key = next(iter(values))
            raise ParameterError(
                f"{table}.{key}: case {case!r} with {name!r} takes no [{table}] keys ("
                + _NO_TABLE.get(table, f"its {table} is the case's") + "); valid tables: "
                + ", ".join(t for t, keys in tables.items() if keys),
                owner=table, name=key, value=values[key])
        v.check_no_unknown(f"{table} ({case})", values, allowed, what="key")
        overrides.update({allowed[k]: val for k, val in values.items()})
    label = doc.get("label")
    if label is None:
        label = f"{case}-{name}"
    elif not isinstance(label, str) or not _LABEL.fullmatch(label):
        _reject("", "label", "be a name of letters, digits, '.', '_' and '-'", label,
                ParameterTypeError if not isinstance(label, str) else ParameterError)
    from types import MappingProxyType

    cfg = TaskRunConfig(case=case, controller=name, overrides=MappingProxyType(overrides),
                        label=label, document=_copy(doc))
    cfg.load()  # the names, once more by the catalogue (as the run will see them)
    return cfg


def task_document(case) -> dict:
    """The run file (a dict; :func:`dumps` writes it) of a task-space
    :class:`~tdcontrol.cases.Case` (``tdcontrol.cases.load("panda-circle", "antsm",
    damping=0.02)``): :func:`from_document` of it runs the same case, bit for bit.

    Raises:
        ParameterTypeError: ``case`` is not a :class:`~tdcontrol.cases.Case`.
        ParameterError: it is not a task-space case, or an override has no key in a run file.
    """
    from .catalogue import Case

    if not isinstance(case, Case):
        _reject("task_document", "case", "be a tdcontrol.cases.Case", case, ParameterTypeError)
    if case.name not in TASK_CASES:
        _reject("task_document", "case", "be a task-space case ("
                + ", ".join(map(repr, TASK_CASES)) + ")", case.name)
    tables = task_tables(case.name, case.controller)
    where = {name: (table, key) for table, mapping in tables.items()
             for key, name in mapping.items()}
    doc = {"case": case.name, "controller": {"name": case.controller}}
    for name, value in case.overrides.items():
        if name not in where:
            _reject("task_document", name, "be an override a run file of "
                    f"{case.name!r} with {case.controller!r} takes", value)
        table, key = where[name]
        if isinstance(value, np.ndarray):
            value = value.tolist()
        doc.setdefault(table, {})[key] = value
    return doc


# -- reading ---------------------------------------------------------------------------------

def load_document(path) -> dict:
    """Parse the TOML file ``path`` into a plain dict (no checks of its content yet).

    Raises:
        OSError: the file is missing or unreadable (``FileNotFoundError``...).
        ParameterError: the file is not valid UTF-8 TOML (the message has line and column),
            too large or nested too deep (:func:`tdcontrol._toml.read_toml`).
    """
    path = Path(path)
    # As OSErrors, which the command line reports as "cannot access <file>: <reason>".
    if not path.exists():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    if path.is_dir():
        raise IsADirectoryError(21, "Is a directory", str(path))
    return read_toml(path, "")


def parse_value(text: str):
    """A command-line value read as a TOML value: ``30`` -> 30, ``[0.05,0.06]`` -> list,
    ``true`` -> True, ``'sat'`` -> "sat". A bare word that is not a TOML value (``sat``,
    ``B``) is taken as a string.

    Raises:
        ParameterError: ``text`` is neither a TOML value nor a bare word.
    """
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        if _BARE_WORD.fullmatch(text.strip()):
            return text.strip()
        raise ParameterError(f"{text!r} is not a TOML value (quote text: 'like this', "
                             "arrays: [1.0, 2.0])", owner="", name="value",
                             value=text) from None


def _task_bare_keys(document: Mapping) -> dict:
    """Bare ``--set`` keys of a task-space run file: each key named as the case's override
    (``damping``, ``duration``, ``radius``, ``disturbance_amplitude``, ``noise_sigma``)."""
    from . import catalogue

    case = document["case"]
    ctrl = document.get("controller")
    name = ctrl.get("name", "antsm") if isinstance(ctrl, Mapping) else "antsm"
    laws = catalogue.controllers(case)
    keys = {"case": ("case",), "label": ("label",)}
    for law in ([name] if name in laws else laws):
        for table, mapping in task_tables(case, law).items():
            keys.update({override: (table, key) for key, override in mapping.items()})
    return keys


def _bare_keys(document: Mapping) -> dict:
    """Bare ``--set`` keys -> their path in the document."""
    if document.get("case") in TASK_CASES:
        return _task_bare_keys(document)
    keys = {"case": ("case",), "label": ("label",)}
    keys.update({k: ("run", k) for k in _RUN_KEYS})
    keys.update({k: ("plant", k) for k in _ARM_KEYS})
    keys.update(_ALIASES)
    ctrl = document.get("controller")
    name = ctrl.get("name") if isinstance(ctrl, Mapping) else None
    names = [name] if name in CONTROLLERS else list(CONTROLLERS)
    for cname in names:
        keys.update({k: ("controller", k) for k in _controller_keys(cname) if k != "name"})
    return keys


def set_value(document: Mapping, assignment: str) -> dict:
    """A copy of ``document`` with ``KEY=VALUE`` applied (``VALUE`` as in
    :func:`parse_value`).

    ``KEY`` is a dotted path (``controller.eta``, ``trajectory.points_deg``,
    ``controller.model.m2``) or a bare name that belongs to one table: a run setting
    (``duration``), an arm parameter (``m2``), a parameter of the file's controller (``eta``),
    ``case``, ``label``, or one of the flat names of :func:`tdcontrol.paper.run`
    (``noise_variant``, ``noise_sigma``, ``disturbance_amplitude``...).

    Raises:
        ParameterError: no ``=``, an unknown key (with the closest valid one) or a bad value.
    """
    key, sep, text = assignment.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ParameterError(f"--set must be KEY=VALUE, got {assignment!r}", owner="--set",
                             name="", value=assignment)
    try:
        value = parse_value(text)
    except ParameterError as exc:
        raise ParameterError(f"--set {key}: {exc}", owner="--set", name=key,
                             value=text) from None
    if "." in key:
        path = tuple(part.strip() for part in key.split("."))
        if path[0] not in SECTIONS:
            hint = v.closest(path[0], SECTIONS)
            raise ParameterError(
                f"--set {key}: unknown table {path[0]!r}; valid: {', '.join(SECTIONS)}"
                + (f" (did you mean {hint!r}?)" if hint else ""), owner="--set", name=key,
                value=key)
        if not all(path):
            raise ParameterError(f"--set key {key!r} has an empty part", owner="--set",
                                 name=key, value=key)
    else:
        bare = _bare_keys(document)
        if key not in bare:
            v.check_no_unknown("--set", [key], bare, what="key")
        path = bare[key]
    doc = _copy(document)
    node = doc
    for i, part in enumerate(path[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        elif not isinstance(child, dict):
            _reject("--set", ".".join(path[: i + 1]), "be a table to set keys in", child,
                    ParameterTypeError)
        node = child
    node[path[-1]] = value
    return doc


def _copy(obj):
    if isinstance(obj, Mapping):
        return {k: _copy(val) for k, val in obj.items()}
    if isinstance(obj, list):
        return [_copy(val) for val in obj]
    return obj


# -- building --------------------------------------------------------------------------------

def from_file(path, overrides=()) -> RunConfig:
    """:func:`load_document`, the ``KEY=VALUE`` ``overrides`` (:func:`set_value`), then
    :func:`from_document` (a model file of the plant is relative to the run file)."""
    doc = load_document(path)
    for item in overrides:
        doc = set_value(doc, item)
    return from_document(doc, base_dir=Path(path).parent)


def from_document(document: Mapping, base_dir=None) -> RunConfig | TaskRunConfig:
    """Build the objects of one run from a parsed run file (see the module docstring); a
    ``case`` naming a task-space case gives a :class:`TaskRunConfig`.

    Raises:
        ParameterTypeError: a table is not a table, or a value has the wrong type.
        ParameterError: an unknown key (the closest valid one suggested), a missing required
            key, or a value a constructor rejects (its own message).
    """
    doc = _table("", "run file", document)
    v.check_no_unknown("run file", doc, _TOP_KEYS, what="key")
    case = doc.get("case")
    if isinstance(case, str) and (case in TASK_CASES or v.closest(case, TASK_CASES)):
        return _task_config(doc)  # a task-space case, or a misspelt one (hinted there)
    if case is not None:
        case = v.check_int("", "case", case, lo=min(paper.CASES), hi=max(paper.CASES))
    defaults = paper.case_settings(case) if case is not None else None

    run = _table("", "run", doc.get("run"))
    v.check_no_unknown("run", run, _RUN_KEYS, what="key")
    dt = v.check_number("run", "dt", run.get("dt", 1e-3), lo=0.0, lo_open=True)
    substeps = v.check_int("run", "substeps", run.get("substeps", 10), lo=1)
    seed = v.check_int("run", "seed", run.get("seed", 0), lo=0)
    velocity = v.check_choice("run", "velocity", run.get("velocity", "difference"),
                              VELOCITY_SOURCES)
    delays = {key: check_delay("run", key, run.get(key, 0))
              for key in DELAY_NAMES}

    plant_table = _table("", "plant", doc.get("plant"))
    effects = _effects(plant_table.pop("effects", None))
    plant = _plant(plant_table, base_dir)
    trajectory = _trajectory(doc.get("trajectory"), case, plant.n)
    if "duration" in run:
        duration = v.check_number("run", "duration", run["duration"], lo=0.0, lo_open=True)
    elif defaults is not None:
        duration = defaults.duration
    elif math.isfinite(trajectory.duration):
        duration = trajectory.duration
    else:
        raise ParameterError(
            f"run.duration is required for a trajectory without an end "
            f"({type(trajectory).__name__})", owner="run", name="duration")
    controller = _controller(_table("", "controller", doc.get("controller")), case, dt,
                             plant.n)
    disturbance = _disturbance("disturbance", doc.get("disturbance"), case)
    noise = _noise(_table("", "noise", doc.get("noise")), case, dt)
    windows = _windows(run["windows"]) if "windows" in run else (
        tuple(paper.WINDOWS[case]) if case is not None else ())
    label = doc.get("label")
    if label is None:
        label = f"case{case}-{controller.name}" if case is not None else controller.name
    elif not isinstance(label, str) or not _LABEL.fullmatch(label):
        _reject("", "label", "be a name of letters, digits, '.', '_' and '-'", label,
                ParameterTypeError if not isinstance(label, str) else ParameterError)
    return RunConfig(plant=plant, controller=controller, trajectory=trajectory,
                     disturbance=disturbance, noise=noise, duration=duration, dt=dt,
                     substeps=substeps, seed=seed, velocity=velocity, case=case,
                     windows=windows, label=label, document=_copy(doc), effects=effects,
                     **delays)


def _effects(value) -> PlantEffects | None:
    """The ``[plant.effects]`` table as a :class:`PlantEffects` (its keys are the
    constructor's; ``stribeck``, ``lugre`` and ``torque_ripple`` are tables of their
    arguments), or None without the table."""
    if value is None:
        return None
    table = _table("plant", "effects", value)
    v.check_no_unknown("plant.effects", table, PlantEffects.__dataclass_fields__, what="key")
    return PlantEffects(**table)


def _plant(table: dict, base_dir=None):
    kind = v.check_choice("plant", "kind", table.pop("kind", "two-link"), _PLANTS)
    if kind == "mujoco":
        return _mujoco_plant(table, base_dir)
    if kind == "robot":
        from ..plants import robots

        if "name" not in table:
            raise ParameterError("plant.name is required for kind 'robot' (one of "
                                 f"{', '.join(robots.available())})", owner="plant",
                                 name="name")
        return robots.load(table.pop("name"), **table)
    v.check_no_unknown(f"plant ({kind})", table, _ARM_KEYS, what="key")
    return paper.arm(**table)


def _mujoco_plant(table: dict, base_dir):
    from ..plants.mujoco import MujocoPlant

    v.check_no_unknown("plant (mujoco)", table, _MUJOCO_KEYS, what="key")
    if "file" not in table:
        raise ParameterError("plant.file is required for kind 'mujoco' (an MJCF or URDF file)",
                             owner="plant", name="file")
    name = table.pop("file")
    if not isinstance(name, str):
        _reject("plant", "file", "be a file name", name, ParameterTypeError)
    path = Path(name)
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    if table.get("timestep") == "substeps":
        table["timestep"] = None
    return MujocoPlant.from_file(path, **table)


def _trajectory(value, case, n: int) -> Trajectory:
    if value is None:
        if case is None:
            raise ParameterError("run file: a [trajectory] table is required without 'case'",
                                 owner="run file", name="trajectory")
        return paper.trajectory(case)
    table = _table("", "trajectory", value)
    kinds = [*TRAJECTORY_KINDS, *TRAJECTORY_KINDS.values()]
    kind = v.check_choice("trajectory", "kind", table.pop("kind", None), kinds)
    cls = TRAJECTORY_KINDS.get(kind, kind)
    for name in _DEGREE_ARGS[cls]:
        deg = f"{name}_deg"
        if deg in table:
            if name in table:
                raise ParameterError(
                    f"trajectory: give either {name!r} [rad] or {deg!r} [deg], not both",
                    owner="trajectory", name=deg, value=table[deg])
            raw = table.pop(deg)
            arr = _numeric("trajectory", deg, raw)
            table[name] = np.deg2rad(arr)
    if cls == "Sinusoid" and "n" not in table:
        table["n"] = n
    allowed = set(_trajectory_args(cls)) | {f"{a}_deg" for a in _DEGREE_ARGS[cls]}
    v.check_no_unknown(f"trajectory ({kind})", table, allowed, what="key")
    return Trajectory.from_dict({"kind": cls, **table})


def read_trajectory(path, n: int) -> Trajectory:
    """The trajectory of a TOML file: its ``[trajectory]`` table (a run file works), or the
    whole file when it has a top-level ``kind``; the keys of a run file's ``[trajectory]``.

    Raises:
        ParameterError: no trajectory in the file, or a bad one (the message says which key).
    """
    doc = load_document(path)
    table = doc.get("trajectory", doc if "kind" in doc else None)
    if table is None:
        raise ParameterError(f"{path}: no [trajectory] table (and no top-level 'kind')",
                             owner=str(path), name="trajectory")
    return _trajectory(table, None, n)


def _trajectory_args(cls_name: str) -> tuple:
    return getattr(trajectories, cls_name)._ARGS


def _numeric(owner: str, name: str, value) -> np.ndarray:
    if isinstance(value, bool | str):
        _reject(owner, name, "be a number or an array of numbers", value, ParameterTypeError)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        _reject(owner, name, "be a number or an array of numbers", value, ParameterTypeError)
    return arr


def _controller(table: dict, case, dt: float, n: int):
    name = table.pop("name", "antsm" if case is not None else None)
    if name is None:
        raise ParameterError("controller.name is required without 'case' (one of "
                             f"{', '.join(map(repr, CONTROLLERS))})", owner="controller",
                             name="name")
    name = v.check_choice("controller", "name", name, CONTROLLERS)
    # [controller.gains.<law>]: gains per law (a design's run file has every law's), so that
    # --controller switches law without editing; the keys of [controller] itself win.
    per_law = _table("controller", "gains", table.pop("gains", None))
    v.check_no_unknown("controller.gains", per_law, CONTROLLERS, what="law")
    own = _table("controller.gains", name, per_law.get(name))
    v.check_no_unknown(f"controller.gains.{name}", own, _controller_keys(name)[1:], what="key")
    table = {**own, **table}
    v.check_no_unknown(f"controller ({name})", table, _controller_keys(name)[1:], what="key")
    if registry.is_model_based(name):
        model = _table("controller", "model", table.pop("model", None))
        v.check_no_unknown("controller.model", model, _ARM_KEYS, what="key")
        return registry.build(name, model=paper.arm(**model), dt=dt, **table)
    params = {}
    if case is not None:
        # The paper's gains are the defaults of a case (they are also the classes' defaults).
        keys = _controller_keys(name)
        params = {k: val for k, val in paper.PAPER_GAINS.items() if k in keys}
    params.update(table)
    return registry.build(name, n, dt=dt, **params)


def _disturbance(owner: str, value, case):
    default = ({"kind": "sine", "amplitude": 1.0, "frequency": 0.5, "phase": 0.0}
               if case is not None and owner == "disturbance" else {"kind": "none"})
    table = _table("", owner, value)
    if "kind" not in table and value is not None and default["kind"] != "none":
        table = {**default, **table}
    elif value is None:
        table = default
    kind = v.check_choice(owner, "kind", table.pop("kind", None), DISTURBANCE_KINDS)
    v.check_no_unknown(f"{owner} ({kind})", table, DISTURBANCE_KINDS[kind], what="key")
    if kind == "none":
        return None
    if kind == "sine":
        return SineDisturbance(**table)
    if kind == "step":
        for key in ("time", "value"):
            if key not in table:
                raise ParameterError(f"{owner}.{key} is required for kind 'step'",
                                     owner=owner, name=key)
        return StepDisturbance(**table)
    parts = table.get("parts")
    if not isinstance(parts, list) or not parts:
        _reject(owner, "parts", "be a non-empty array of disturbance tables", parts,
                ParameterTypeError)
    built = [_disturbance(f"{owner}.parts[{i}]", part, None) for i, part in enumerate(parts)]
    return SumDisturbance(*[b for b in built if b is not None])


def _noise(table: dict, case, dt: float) -> MeasurementNoise | None:
    v.check_no_unknown("noise", table, _NOISE_KEYS, what="key")
    if "sigma" in table and "power" in table:
        raise ParameterError("noise: give either 'sigma' [rad] or 'power' [rad^2 s], not both",
                             owner="noise", name="power", value=table["power"])
    if "sample_time" in table and "power" not in table:
        raise ParameterError("noise.sample_time needs 'power'", owner="noise",
                             name="sample_time", value=table["sample_time"])
    merged = {}
    if case is not None:
        s = paper.case_settings(case)
        merged = {"sigma": s.noise_sigma, "variant": s.noise_variant}
    if "power" in table:
        merged.pop("sigma", None)
    merged.update(table)
    variant = v.check_choice("noise", "variant", merged.pop("variant", "A"), NOISE_VARIANTS)
    if "power" in merged:
        noise = MeasurementNoise.band_limited(merged["power"], merged.get("sample_time", dt),
                                              variant)
    elif "sigma" in merged:
        noise = MeasurementNoise(merged["sigma"], variant)
    else:
        return None
    return None if not np.any(np.asarray(noise.sigma) > 0.0) else noise


def _windows(value) -> tuple:
    arr = v.check_array("run", "windows", value, (None, 2))
    for i, (t0, t1) in enumerate(arr):
        if not t0 < t1:
            _reject("run", f"windows[{i}]", "be [t0, t1] with t0 < t1", [t0, t1])
    return tuple((float(t0), float(t1)) for t0, t1 in arr)


# -- writing ---------------------------------------------------------------------------------

def dumps(document: Mapping) -> str:
    """The document as TOML text that :func:`load_document` reads back to the same dict
    (scalars, arrays and tables; arrays of tables are written inline)."""
    lines = []
    scalars = {k: val for k, val in document.items() if not isinstance(val, Mapping)}
    for key, val in scalars.items():
        lines.append(f"{_key(key)} = {_value(val)}")
    _tables(lines, [], {k: val for k, val in document.items() if isinstance(val, Mapping)})
    return "\n".join(lines) + "\n"


def _tables(lines: list, prefix: list, tables: Mapping) -> None:
    for name, table in tables.items():
        path = [*prefix, name]
        if lines:
            lines.append("")
        lines.append("[" + ".".join(_key(p) for p in path) + "]")
        for key, val in table.items():
            if not isinstance(val, Mapping):
                lines.append(f"{_key(key)} = {_value(val)}")
        _tables(lines, path, {k: val for k, val in table.items() if isinstance(val, Mapping)})


def _key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _string(key)


def _string(text: str) -> str:
    escaped = (text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
               .replace("\t", "\\t"))
    return f'"{escaped}"'


def _value(val) -> str:
    if isinstance(val, bool):
        return "true" if val else "false"
    if isinstance(val, int):
        return str(val)
    if isinstance(val, float):
        if math.isnan(val):
            return "nan"
        if math.isinf(val):
            return "inf" if val > 0 else "-inf"
        return repr(val)
    if isinstance(val, str):
        return _string(val)
    if isinstance(val, Mapping):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in val.items()) + "}"
    if isinstance(val, list | tuple | np.ndarray):
        return "[" + ", ".join(_value(x) for x in (val.tolist() if isinstance(val, np.ndarray)
                                                   else val)) + "]"
    if isinstance(val, np.generic):
        return _value(val.item())
    raise ParameterTypeError(f"dumps: cannot write a value of type {type(val).__name__}",
                             owner="dumps", name="value", value=val)
