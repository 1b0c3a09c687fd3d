"""The one name -> controller registry: :func:`build` makes any controller of tdcontrol from its
command-line name (``"antsm"``) and its parameters by their paper names, in joint space or in
task space (``space="task"``); :func:`names` is the one source of every list of controller
names (the study's, the figures', the robot scenarios', the task-space cases').

Each controller is registered once, in :data:`REGISTRY`, with its metadata
(:class:`ControllerInfo`): its role (``"paper"``: the paper's three laws; ``"extra"``: classical
TDC; ``"baseline"``: the model-based computed torque and the comparison baselines), whether it
is model-free, the spaces it exists in (``"joint"``, ``"task"``), its tags and whether it is a
comparison baseline. The names and every controller's parameters are read off the classes
themselves (their ``name``, ``law_gains`` and constructor signature).

**Comparison baselines.** ``pid``, ``pd-gravity``, ``pd-ndob`` and ``tde-sta``
(``docs/baselines.md``) are built by name like any other (:func:`build`, ``paper.run``,
``robots.run``, ``tdcontrol run --controller``), but :func:`names` leaves them out unless asked
(``comparison=True`` or ``None``): the lists the studies, tables and figures are made of, and
:data:`NAMES`, stay the paper study's. :data:`CONTROLLERS` has them all.

**Order.** :func:`names` returns names in the order of registration, whatever the filter:
``antsm, cntsm, ntsm, tdc, computed-torque`` (then ``pid, pd-gravity, pd-ndob, tde-sta`` with
``comparison=None``). Tables, figures and output files list controllers in that order, so it
is part of the output format (a test pins it).

>>> from tdcontrol.controllers import build, parameters
>>> from tdcontrol.controllers.registry import names
>>> ctrl = build("antsm", 7, eta=30.0, dt=2e-3)
>>> parameters("tdc")
('kp', 'kd', 'M_bar', 'L', 'accel_cutoff', 'tau_max', 'continuous_joints')
>>> names(role="paper")
('antsm', 'cntsm', 'ntsm')
>>> names(space="task", model_free=True)
('antsm', 'cntsm', 'ntsm', 'tdc')
>>> names(comparison=True)
('pid', 'pd-gravity', 'pd-ndob', 'tde-sta')
"""

from __future__ import annotations

import functools
import inspect
from dataclasses import dataclass

from .. import _validate as v
from ..errors import ParameterError
from . import task_space as TS
from .antsm import ANTSM
from .base import ESTIMATOR_OPTIONS, Controller
from .baselines import PDNDOB, PID, TDESTA, ComputedTorque, PDGravity
from .cntsm import CNTSM
from .gains import BASELINE_DEFAULTS, PAPER_DT, defaults_for_dt
from .laws import LAWS
from .ntsm import NTSM
from .tdc import TDC

__all__ = ["CONTROLLERS", "NAMES", "build", "controller_class", "parameters", "law_gains",
           "tunable_gains", "is_model_based", "has_tde", "estimator_options", "TASK_SPACE",
           "build_task_space", "task_space_parameters", "gains_for_dt", "ControllerInfo",
           "REGISTRY", "ROLES", "SPACES", "TAGS", "info", "names", "register", "unregister"]

#: The roles a controller plays in the study, in this order; ``"user"`` for the controllers a
#: user registers (:func:`register`).
ROLES = ("paper", "extra", "baseline", "user")
#: The spaces a control law acts in: joint coordinates, or the end effector's (handed a
#: kinematics, :mod:`.task_space`).
SPACES = ("joint", "task")


@dataclass(frozen=True)
class ControllerInfo:
    """One registered controller and its metadata.

    Attributes:
        name: its name on the command line and in files (``"antsm"``).
        role: ``"paper"`` (one of the paper's three laws), ``"extra"`` (classical TDC, not in
            the paper's figures) or ``"baseline"`` (the model-based reference and the
            comparison baselines).
        model_free: True for the TDC family and the other laws handed no model.
        spaces: the spaces it exists in, of :data:`SPACES`.
        tags: free labels for :func:`names` (``"paper"``, ``"proposed"``, ``"extra"``,
            ``"tdc-family"``, ``"sliding-mode"``, ``"adaptive"``, ``"model-based"``, and the
            comparison baselines' ``"comparison"``, ``"pid"``, ``"observer"``,
            ``"super-twisting"``).
        description: what it stands for, one line.
        joint: the joint-space class. task: the task-space class, or None.
        comparison: a comparison baseline of the literature, outside the paper's study:
            :func:`names` lists it only when asked.
    """

    name: str
    role: str
    model_free: bool
    spaces: tuple[str, ...]
    tags: tuple[str, ...]
    description: str
    joint: type[Controller]
    task: type[TS.TaskSpaceController] | None = None
    comparison: bool = False


def _entry(joint, task, *, role, tags, description, comparison=False) -> ControllerInfo:
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}")
    if task is not None and task.model_based != joint.model_based:
        raise ValueError(f"{joint.name}: the task-space form must share model_based")
    spaces = ("joint",) + (("task",) if task is not None else ())
    return ControllerInfo(name=joint.name, role=role, model_free=not joint.model_based,
                          spaces=spaces, tags=tuple(dict.fromkeys((role, *tags))),
                          description=description, joint=joint, task=task,
                          comparison=comparison)


#: Every controller by name, in the order of registration: the order of :func:`names`, of
#: the tables, the figures and the output files.
REGISTRY: dict[str, ControllerInfo] = {e.name: e for e in (
    _entry(ANTSM, TS.TaskSpaceANTSM, role="paper",
           tags=("proposed", "tdc-family", "sliding-mode", "adaptive"),
           description="proposed (paper, eq. 39)"),
    _entry(CNTSM, TS.TaskSpaceCNTSM, role="paper", tags=("tdc-family", "sliding-mode"),
           description="paper's Controller 2 (eq. 37)"),
    _entry(NTSM, TS.TaskSpaceNTSM, role="paper", tags=("tdc-family", "sliding-mode"),
           description="paper's Controller 3 (eq. 38)"),
    _entry(TDC, TS.TaskSpaceTDC, role="extra", tags=("tdc-family",),
           description="classical TDC (eq. 6)"),
    _entry(ComputedTorque, TS.TaskSpaceComputedTorque, role="baseline",
           tags=("extra", "model-based"), description="model-based computed torque"),
    # The comparison baselines (docs/baselines.md): by name only, not in the study's lists.
    _entry(PID, None, role="baseline", tags=("comparison", "pid"), comparison=True,
           description="PID, model-free, no TDE"),
    _entry(PDGravity, None, role="baseline", tags=("comparison", "model-based"),
           comparison=True, description="PD plus gravity (Takegaki and Arimoto 1981)"),
    _entry(PDNDOB, None, role="baseline", tags=("comparison", "model-based", "observer"),
           comparison=True,
           description="computed torque with a nonlinear disturbance observer (Chen et al. "
                       "2000)"),
    _entry(TDESTA, None, role="baseline",
           tags=("comparison", "tdc-family", "sliding-mode", "super-twisting"), comparison=True,
           description="TDE with a super-twisting reaching law (Kali et al. 2018)"),
)}
#: Every tag of :data:`REGISTRY`, in order of first use.
TAGS = tuple(dict.fromkeys(t for e in REGISTRY.values() for t in e.tags))


def info(name: str) -> ControllerInfo:
    """The :class:`ControllerInfo` of controller ``name``.

    Raises:
        ParameterError: unknown name (the valid ones are listed).
    """
    return REGISTRY[v.check_choice("controllers", "name", name, REGISTRY)]


def names(role: str | None = None, space: str | None = None, tag: str | None = None,
          model_free: bool | None = None, comparison: bool | None = False) -> tuple[str, ...]:
    """The names of the registered controllers that match every filter given, in the order of
    registration (``antsm, cntsm, ntsm, tdc, computed-torque``, the tables' order).

    Args:
        role: one of :data:`ROLES`. space: one of :data:`SPACES` (the controllers that exist
            in it). tag: one of :data:`TAGS`. model_free: True for the controllers handed no
            model, False for the model-based ones.
        comparison: False (default): leave the comparison baselines out (the lists of the
            paper's study); True: those alone; None: every controller.

    Raises:
        ParameterError: an unknown role, space or tag (the valid ones are listed).

    >>> names(model_free=True)
    ('antsm', 'cntsm', 'ntsm', 'tdc')
    >>> names(tag="extra")
    ('tdc', 'computed-torque')
    """
    own = "controllers.names"
    if role is not None:
        v.check_choice(own, "role", role, ROLES)
    if space is not None:
        v.check_choice(own, "space", space, SPACES)
    if tag is not None:
        v.check_choice(own, "tag", tag, TAGS)
    if model_free is not None and not isinstance(model_free, bool):
        v.reject(own, "model_free", "be True, False or None", model_free)
    if comparison is not None and not isinstance(comparison, bool):
        v.reject(own, "comparison", "be True, False or None", comparison)
    return tuple(e.name for e in REGISTRY.values()
                 if (role is None or e.role == role) and (space is None or space in e.spaces)
                 and (tag is None or tag in e.tags)
                 and (model_free is None or e.model_free == model_free)
                 and (comparison is None or e.comparison == comparison))


#: Controller name -> joint-space class, in the order of :data:`REGISTRY`: every controller
#: :func:`build` accepts, the comparison baselines included.
CONTROLLERS = {e.name: e.joint for e in REGISTRY.values()}
#: The controllers of the paper's study and the user's (:func:`names`): every name of
#: :data:`CONTROLLERS` but the comparison baselines'.
NAMES = names()



def register(joint: type[Controller], *, role: str = "user", tags: tuple[str, ...] = (),
             description: str = "", task: type[TS.TaskSpaceController] | None = None
             ) -> ControllerInfo:
    """Register the controller class ``joint`` under its :attr:`~Controller.name`, so that
    :func:`build`, ``paper.run(case, name)``, batches, sweeps and tuning take it by name (a
    law of one's own: ``docs/extending.md``). It comes after the built-in controllers in
    :func:`names`; the study's own lists of controllers do not change.

    Raises:
        ParameterError: the name is taken, or ``joint`` is not a Controller class.
    """
    global NAMES
    own = "controllers.register"
    if not (isinstance(joint, type) and issubclass(joint, Controller)):
        v.reject(own, "joint", "be a subclass of tdcontrol.controllers.Controller", joint)
    if joint.name in REGISTRY:
        v.reject(own, "joint", f"have a name not yet registered ({joint.name!r} is)", joint)
    entry = _entry(joint, task, role=v.check_choice(own, "role", role, ROLES), tags=tags,
                   description=description or _first_line(joint.__doc__) or joint.name)
    REGISTRY[entry.name] = entry
    CONTROLLERS[entry.name] = joint
    NAMES = names()
    return entry


def _first_line(doc: str | None) -> str:
    """The first line of a docstring, or an empty string."""
    return doc.strip().splitlines()[0] if doc and doc.strip() else ""


def unregister(name: str) -> None:
    """Remove a controller :func:`register` added (the built-in ones stay).

    Raises:
        ParameterError: ``name`` is not a registered user controller.
    """
    global NAMES
    user = tuple(n for n, e in REGISTRY.items() if e.role == "user")
    v.check_choice("controllers.unregister", "name", name, user)
    del REGISTRY[name]
    del CONTROLLERS[name]
    NAMES = names()


# Constructor arguments that are not parameters of the law: the joint count, the model of the
# model-based baseline, and the sample period and bad-measurement policy of the real-time loop;
# and the velocity estimator's keywords (base.ESTIMATOR_OPTIONS: ``velocity`` is also the
# simulator's velocity source among the overrides of the cases, so it is not a parameter
# there; build takes them).
_STRUCTURAL = ("n", "model", "dt", "on_bad_measurement", *ESTIMATOR_OPTIONS)


def controller_class(name: str) -> type[Controller]:
    """The class registered as ``name``.

    Raises:
        ParameterError: unknown name (the valid ones are listed).
    """
    return CONTROLLERS[v.check_choice("controllers", "name", name, CONTROLLERS)]


def parameters(name: str) -> tuple[str, ...]:
    """The parameters of controller ``name`` by their paper names, in signature order: its law's
    gains, the TDE's ``M_bar`` and ``L``, and the options (``accel_cutoff``, ``tau_max``...);
    not the velocity estimator's keywords (:func:`estimator_options`), which :func:`build`
    takes besides."""
    return _class_parameters(controller_class(name))


@functools.cache
def _class_parameters(cls) -> tuple[str, ...]:
    # Read once per class: inspect.signature took a third of building a controller.
    return tuple(p for p in inspect.signature(cls).parameters if p not in _STRUCTURAL)


def estimator_options(name: str) -> tuple[str, ...]:
    """The velocity estimator's keywords controller ``name`` takes (``docs/estimators.md``):
    ``velocity``, ``velocity_options`` and, for a law with a TDE, ``filtered_tde``; none for a
    controller without them (a user's class that does not pass them on)."""
    return _class_estimator_options(controller_class(name))


@functools.cache
def _class_estimator_options(cls) -> tuple[str, ...]:
    return tuple(p for p in inspect.signature(cls).parameters if p in ESTIMATOR_OPTIONS)


def law_gains(name: str) -> tuple[str, ...]:
    """The gains of controller ``name``'s law itself (``Controller.law_gains``)."""
    return controller_class(name).law_gains


def is_model_based(name: str) -> bool:
    """Whether controller ``name`` is handed a model (the baselines) rather than model-free."""
    return controller_class(name).model_based


def has_tde(name: str) -> bool:
    """Whether controller ``name`` uses the TDE of eq. (4) (and so ``M_bar`` and ``L``): the
    TDC family and the user's laws do; the model-based baselines and PID do not."""
    cls = controller_class(name)
    return not cls.model_based and (cls.law not in LAWS or LAWS[cls.law].tde)


def _defaults(cls, dt: float, tde_bandwidth: float | None = None) -> dict:
    """The default gains of class ``cls``'s law at ``dt`` (a comparison baseline's own
    table of :data:`~tdcontrol.controllers.gains.BASELINE_DEFAULTS` included)."""
    baseline = cls.name if cls.name in BASELINE_DEFAULTS else None
    return defaults_for_dt(cls.law_gains, dt, tde_bandwidth, baseline=baseline)


def tunable_gains(name: str) -> tuple[str, ...]:
    """The numeric gains of a model-free controller's law, then ``M_bar``: what a tuner
    searches (``switching`` and other choices are kept as given).

    Raises:
        ParameterError: ``name`` is the model-based baseline (nothing model-free to tune).
    """
    cls = controller_class(name)
    if cls.model_based:
        v.reject("controllers.tunable_gains", "name", "name a model-free controller", name)
    # The numeric gains are those with a default at the paper's period (a rate-dependent
    # default is None in the signature; K0, also None, has none and follows K_min).
    rated = _defaults(cls, PAPER_DT)
    defaults = inspect.signature(cls).parameters
    numeric = tuple(g for g in cls.law_gains
                    if g in rated or (isinstance(defaults[g].default, int | float)
                                      and not isinstance(defaults[g].default, bool)))
    # PID has no TDE, hence no M_bar to tune.
    return (*numeric, "M_bar") if "M_bar" in defaults else numeric


def gains_for_dt(name: str, dt: float, *, tde_bandwidth: float | None = None) -> dict:
    """The default gains of controller ``name`` (``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"``,
    ``"computed-torque"``, and the comparison baselines ``"pid"``, ``"pd-gravity"``,
    ``"pd-ndob"``, ``"tde-sta"``) at the sample period ``dt`` [s]: the paper's values at 1 ms
    (a baseline's of :data:`~tdcontrol.controllers.gains.BASELINE_DEFAULTS`) moved by
    :func:`~tdcontrol.controllers.rescale_gains` (module :mod:`tdcontrol.controllers.gains`).

    ``tde_bandwidth`` [rad/s]: the bandwidth of the sampled TDE loop for the ``M_bar``, velocity
    estimator and latency used (:meth:`tdcontrol.analysis.LoopPoles.bandwidth`). A law without a
    robust term (TDC) is then kept no faster than its TDE; the sliding-mode laws and tde-sta
    keep the rate's gains (see the module notes of :mod:`tdcontrol.controllers.gains`), and the
    laws without a TDE ignore it.

    >>> gains_for_dt("tdc", 0.02)
    {'kp': 25.0, 'kd': 10.0}
    >>> gains_for_dt("tdc", 0.01, tde_bandwidth=2.0)     # TDE at 2 rad/s: T_s = 5
    {'kp': 4.0, 'kd': 4.0}
    """
    cls = controller_class(name)
    robust = cls.law in LAWS and LAWS[cls.law].robust
    return _defaults(cls, dt, None if robust or not has_tde(name) else tde_bandwidth)


def build(name: str, n: int | None = None, *, space: str = "joint", kinematics=None,
          **params) -> Controller:
    """The controller ``name`` with ``params`` (every other parameter at its default), in
    joint space or, with ``space="task"``, its task-space form (:mod:`.task_space`) on
    ``kinematics`` (:func:`build_task_space`).

    Args:
        name: one of :data:`CONTROLLERS` (``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"``,
            ``"computed-torque"``, the comparison baselines ``"pid"``, ``"pd-gravity"``,
            ``"pd-ndob"``, ``"tde-sta"``); in task space one of ``names(space="task")``.
        n: number of joints; for a model-based controller (``"computed-torque"``,
            ``"pd-gravity"``, ``"pd-ndob"``) it may be left out (the model's), and must equal
            ``model.n`` when given; in task space it may be left out (the kinematics'), and
            must equal ``kinematics.n`` when given.
        space: ``"joint"`` (default) or ``"task"``.
        kinematics: the end effector's :class:`~tdcontrol.kinematics.Kinematics`; needed in
            task space, refused in joint space.
        **params: any of :func:`parameters` ``(name)`` (in task space
            :func:`task_space_parameters`), and ``dt`` [s], ``on_bad_measurement``, the
            velocity estimator's ``velocity``, ``velocity_options``, ``filtered_tde``
            (:func:`estimator_options`; joint space only); the model-based controllers need
            ``model``.

    Raises:
        ParameterError: unknown name, space or parameter (the valid ones are listed), or a
            value the controller rejects.

    >>> from tdcontrol.plants.two_link import TwoLinkArm
    >>> build("antsm", space="task", kinematics=TwoLinkArm().kinematics()).name
    'task-antsm'
    """
    space = v.check_choice("controllers.build", "space", space, SPACES)
    if space == "task":
        own = f"controllers.build({name!r}, space='task')"
        _refuse_task_estimator(own, params)
        if kinematics is None:
            v.reject(own, "kinematics", "be given in task space", kinematics)
        ctrl = build_task_space(name, kinematics, **params)
        if n is not None and v.check_int(own, "n", n, lo=1) != ctrl.n:
            v.reject(own, "n", f"equal the kinematics' n = {ctrl.n}", n)
        return ctrl
    cls = controller_class(name)
    own = f"controllers.build({name!r})"
    if kinematics is not None:
        v.reject(own, "kinematics", "be given only with space='task'", kinematics)
    allowed = (*parameters(name), "dt", "on_bad_measurement", *estimator_options(name))
    if cls.model_based:
        model = params.pop("model", None)
        if model is None:
            v.reject(own, "model", f"be given: {name!r} is handed a model explicitly", model)
        v.check_no_unknown(own, params, allowed)
        ctrl = cls(model, **params)
        if n is not None and v.check_int(own, "n", n, lo=1) != ctrl.n:
            v.reject(own, "n", f"equal the model's n = {ctrl.n}", n)
        return ctrl
    v.check_no_unknown(own, params, allowed)
    return cls(v.check_int(own, "n", 2 if n is None else n, lo=1), **params)


#: The task-space forms (:mod:`.task_space`) by the name of the joint-space law they carry
#: over, in the order of :data:`REGISTRY`; they are handed a kinematics instead of a joint
#: count.
TASK_SPACE = {e.name: e.task for e in REGISTRY.values() if e.task is not None}


def task_space_parameters(name: str) -> tuple[str, ...]:
    """The parameters of the task-space form of ``name``, in signature order (its law's gains,
    the task options ``orientation``, ``damping``, ``posture``, ``posture_kp``,
    ``posture_kd``, the TDE's ``M_bar`` and ``L``, the options)."""
    cls = TASK_SPACE[v.check_choice("controllers.task_space", "name", name, TASK_SPACE)]
    skip = (*_STRUCTURAL, "kinematics")
    return tuple(p for p in inspect.signature(cls).parameters if p not in skip)


def _refuse_task_estimator(own: str, params: dict) -> None:
    """The task-space forms differentiate in Python and take backward differences only: a
    velocity estimator other than the default is refused by name."""
    velocity = params.get("velocity", "difference")
    if velocity != "difference" or params.get("filtered_tde", False) or params.get(
            "velocity_options"):
        key = "velocity" if velocity != "difference" else (
            "filtered_tde" if params.get("filtered_tde", False) else "velocity_options")
        raise ParameterError(
            f"{own}: {key}={params[key]!r} is not available in task space: the task-space "
            "controllers take backward differences only (velocity='difference'); the "
            "estimators (docs/estimators.md) run in joint space", owner=own, name=key,
            value=params[key])
    for key in ESTIMATOR_OPTIONS:
        params.pop(key, None)


def build_task_space(name: str, kinematics, **params) -> TS.TaskSpaceController:
    """The task-space form of controller ``name`` on ``kinematics``, with ``params`` (every
    other parameter at its default); ``"computed-torque"`` needs ``model``.

    Raises:
        ParameterError: unknown name or parameter (the valid ones are listed), or a value the
            controller rejects.
    """
    own = f"controllers.build_task_space({name!r})"
    _refuse_task_estimator(own, params)
    allowed = (*task_space_parameters(name), "dt", "on_bad_measurement")
    cls = TASK_SPACE[name]
    if cls.model_based:
        model = params.pop("model", None)
        if model is None:
            v.reject(own, "model", f"be given: {name!r} is handed a model explicitly", model)
        v.check_no_unknown(own, params, allowed)
        return cls(model, kinematics, **params)
    v.check_no_unknown(own, params, allowed)
    return cls(kinematics, **params)
