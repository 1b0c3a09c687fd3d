"""The one name -> controller registry: :func:`build` makes any controller of tdcontrol from its
command-line name (``"antsm"``) and its parameters by their paper names.

The names and every controller's parameters are read off the classes themselves (their ``name``,
``law_gains`` and constructor signature), so a new control law is registered by adding its class
to :data:`CONTROLLERS` and nothing else.

>>> from tdcontrol.controllers import build, parameters
>>> ctrl = build("antsm", 7, eta=30.0, dt=2e-3)
>>> parameters("tdc")
('kp', 'kd', 'M_bar', 'L', 'accel_cutoff', 'tau_max', 'continuous_joints')
"""

from __future__ import annotations

import functools
import inspect

from .. import _validate as v
from .antsm import ANTSM
from .base import Controller
from .baselines import ComputedTorque
from .cntsm import CNTSM
from .gains import PAPER_DT, defaults_for_dt
from .ntsm import NTSM
from .task_space import (
    TaskSpaceANTSM,
    TaskSpaceCNTSM,
    TaskSpaceComputedTorque,
    TaskSpaceController,
    TaskSpaceNTSM,
    TaskSpaceTDC,
)
from .tdc import TDC

__all__ = ["CONTROLLERS", "NAMES", "build", "controller_class", "parameters", "law_gains",
           "tunable_gains", "is_model_based", "TASK_SPACE", "build_task_space",
           "task_space_parameters", "gains_for_dt"]

#: Controller name -> class, in the order tables list them.
CONTROLLERS = {cls.name: cls for cls in (ANTSM, CNTSM, NTSM, TDC, ComputedTorque)}
#: The names :func:`build` accepts.
NAMES = tuple(CONTROLLERS)

# Constructor arguments that are not parameters of the law: the joint count, the model of the
# model-based baseline, and the sample period and bad-measurement policy of the real-time loop.
_STRUCTURAL = ("n", "model", "dt", "on_bad_measurement")


def controller_class(name: str) -> type[Controller]:
    """The class registered as ``name``.

    Raises:
        ParameterError: unknown name (the valid ones are listed).
    """
    return CONTROLLERS[v.check_choice("controllers", "name", name, NAMES)]


def parameters(name: str) -> tuple[str, ...]:
    """The parameters of controller ``name`` by their paper names, in signature order: its law's
    gains, the TDE's ``M_bar`` and ``L``, and the options (``accel_cutoff``, ``tau_max``...)."""
    return _class_parameters(controller_class(name))


@functools.cache
def _class_parameters(cls) -> tuple[str, ...]:
    # Read once per class: inspect.signature took a third of building a controller.
    return tuple(p for p in inspect.signature(cls).parameters if p not in _STRUCTURAL)


def law_gains(name: str) -> tuple[str, ...]:
    """The gains of controller ``name``'s law itself (``Controller.law_gains``)."""
    return controller_class(name).law_gains


def is_model_based(name: str) -> bool:
    """Whether controller ``name`` is handed a model (the baseline) rather than model-free."""
    return controller_class(name).model_based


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
    rated = defaults_for_dt(cls.law_gains, PAPER_DT)
    defaults = inspect.signature(cls).parameters
    numeric = tuple(g for g in cls.law_gains
                    if g in rated or (isinstance(defaults[g].default, int | float)
                                      and not isinstance(defaults[g].default, bool)))
    return (*numeric, "M_bar")


def gains_for_dt(name: str, dt: float) -> dict:
    """The default gains of controller ``name`` (``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"``,
    ``"computed-torque"``) at the sample period ``dt`` [s]: the paper's values at 1 ms moved by
    :func:`~tdcontrol.controllers.rescale_gains` (module :mod:`tdcontrol.controllers.gains`).

    >>> gains_for_dt("tdc", 0.02)
    {'kp': 25.0, 'kd': 10.0}
    """
    return defaults_for_dt(controller_class(name).law_gains, dt)


def build(name: str, n: int | None = None, **params) -> Controller:
    """The controller ``name`` with ``params`` (every other parameter at its default).

    Args:
        name: one of :data:`NAMES` (``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"``,
            ``"computed-torque"``).
        n: number of joints; for ``"computed-torque"`` it may be left out (the model's), and
            must equal ``model.n`` when given.
        **params: any of :func:`parameters` ``(name)``, and ``dt`` [s],
            ``on_bad_measurement``; ``"computed-torque"`` needs ``model``.

    Raises:
        ParameterError: unknown name or parameter (the valid ones are listed), or a value the
            controller rejects.
    """
    cls = controller_class(name)
    own = f"controllers.build({name!r})"
    allowed = (*parameters(name), "dt", "on_bad_measurement")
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
#: over; they are handed a kinematics instead of a joint count.
TASK_SPACE = {"antsm": TaskSpaceANTSM, "cntsm": TaskSpaceCNTSM, "ntsm": TaskSpaceNTSM,
              "tdc": TaskSpaceTDC, "computed-torque": TaskSpaceComputedTorque}


def task_space_parameters(name: str) -> tuple[str, ...]:
    """The parameters of the task-space form of ``name``, in signature order (its law's gains,
    the task options ``orientation``, ``damping``, ``posture``, ``posture_kp``,
    ``posture_kd``, the TDE's ``M_bar`` and ``L``, the options)."""
    cls = TASK_SPACE[v.check_choice("controllers.task_space", "name", name, TASK_SPACE)]
    skip = (*_STRUCTURAL, "kinematics")
    return tuple(p for p in inspect.signature(cls).parameters if p not in skip)


def build_task_space(name: str, kinematics, **params) -> TaskSpaceController:
    """The task-space form of controller ``name`` on ``kinematics``, with ``params`` (every
    other parameter at its default); ``"computed-torque"`` needs ``model``.

    Raises:
        ParameterError: unknown name or parameter (the valid ones are listed), or a value the
            controller rejects.
    """
    allowed = (*task_space_parameters(name), "dt", "on_bad_measurement")
    own = f"controllers.build_task_space({name!r})"
    cls = TASK_SPACE[name]
    if cls.model_based:
        model = params.pop("model", None)
        if model is None:
            v.reject(own, "model", f"be given: {name!r} is handed a model explicitly", model)
        v.check_no_unknown(own, params, allowed)
        return cls(model, kinematics, **params)
    v.check_no_unknown(own, params, allowed)
    return cls(kinematics, **params)
