"""The controller's step (``controllers.kernels``) and its specialisation for the paper's runs:
``controller_step(..., general=None)`` compiles only the paper's laws and options
(``PAPER_LAWS``), and ``paper_step`` admits exactly the configurations it runs."""

import numpy as np
import pytest
from numba import njit

from tdcontrol import plants
from tdcontrol.controllers import kernels as K
from tdcontrol.controllers import registry

PAPER = registry.names()  # antsm, cntsm, ntsm, tdc, computed-torque
OTHERS = registry.names(comparison=True)


def _build(name, **params):
    if registry.is_model_based(name):
        params.setdefault("model", plants.TwoLinkArm())
    return registry.build(name, 2, **params)


def _arrays(ctrl):
    """The step's arrays of a fresh copy of ``ctrl``'s state."""
    return (ctrl.icfg, ctrl.fcfg, ctrl.gains, ctrl.M_bar, ctrl.state.copy(), np.zeros((2, 2)),
            np.zeros(2), np.empty((4, 2)), np.empty((4, 2)))


def test_the_paper_laws_are_the_lists_of_the_paper_study():
    assert sorted(int(_build(name).icfg[0]) for name in PAPER) == sorted(K.PAPER_LAWS)


@pytest.mark.parametrize("name", PAPER)
def test_paper_step_admits_the_paper_laws_with_their_defaults(name):
    ctrl = _build(name)
    assert K.paper_step(ctrl.icfg, ctrl.gains)
    # A batch's gains, run first.
    assert K.paper_step(ctrl.icfg, np.stack([ctrl.gains, ctrl.gains]))


@pytest.mark.parametrize("name", OTHERS)
def test_paper_step_refuses_the_comparison_baselines(name):
    ctrl = _build(name)
    assert not K.paper_step(ctrl.icfg, ctrl.gains)


@pytest.mark.parametrize("option", [
    {"velocity": "levant"}, {"velocity": "kalman"}, {"filtered_tde": True},
    {"on_bad_measurement": "hold"}, {"continuous_joints": [False, True]},
], ids=["levant", "kalman", "filtered-tde", "hold", "wrapped-joint"])
def test_paper_step_refuses_the_options_it_does_not_compile(option):
    params = dict(option)
    if "filtered_tde" in params:
        params["accel_cutoff"] = 50.0
    ctrl = _build("antsm", **params)
    assert not K.paper_step(ctrl.icfg, ctrl.gains)
    gains = np.stack([_build("antsm").gains, ctrl.gains])  # one run of a batch is enough
    assert not K.paper_step(ctrl.icfg, gains)


def _callees(general):
    """The compiled functions a fresh compile of the step's body types, for ``general``."""
    fresh = njit(K.controller_step.py_func)
    arrays = _arrays(_build("antsm"))
    q = np.zeros(2)
    fresh(*arrays[:5], q, q, False, np.zeros((3, 2)), *arrays[5:], general)
    (cres,) = fresh.overloads.values()
    names = set()
    for typ in cres.fndesc.typemap.values():
        dispatcher = getattr(typ, "dispatcher", None)
        if dispatcher is not None:
            names.add(dispatcher.py_func.__name__)
    return names


def test_the_paper_step_types_none_of_the_other_laws_and_options():
    """What ``general=None`` is for: the other laws, the estimators, the filtered TDE's and the
    hold's code are never typed (so never compiled) in the paper's step, which types the
    paper's laws' functions (compiled functions like the ones left out, so the test sees
    them). The loop's tests hold the two steps to the same bits
    (``tests/simulation/test_loop_speed_paths.py``)."""
    paper = _callees(None)
    assert {"bracket", "adapt", "surface", "_is_finite_vec"} <= paper
    left_out = {"_comparison_law", "_comparison_torque", "_observe", "_estimator", "_hold",
                "wrap_angle", "user_bracket"}
    assert not left_out & paper
    source = K.controller_step.py_func.__globals__
    assert all(name in source for name in left_out - {"user_bracket"})
