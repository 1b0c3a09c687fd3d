"""The controller's step (``controllers.kernels``) and its specialisation for the paper's runs:
``controller_step(..., general=None)`` compiles only the paper's laws and options
(``PAPER_LAWS``), gives the same bits as the general step on them, and ``paper_step`` admits
exactly the configurations it runs."""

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


@pytest.mark.parametrize("name, params", [(name, {}) for name in PAPER]
                         + [("antsm", {"switching": "sign"})])
def test_the_paper_step_equals_the_general_step_bit_for_bit(name, params):
    ctrl = _build(name, **params)
    paper, general = _arrays(ctrl), _arrays(ctrl)
    rng = np.random.default_rng(4)
    M_model = np.array([[0.3, 0.05], [0.05, 0.1]])
    for k in range(300):
        q = 0.1 * np.sin(0.01 * k + np.array([0.0, 1.0])) + 1e-5 * rng.normal(size=2)
        ref = np.array([np.sin(0.01 * k) * np.ones(2), np.cos(0.01 * k) * np.ones(2),
                        -np.sin(0.01 * k) * np.ones(2)])
        for arrays in (paper, general):
            arrays[5][:] = M_model
            arrays[6][:] = (0.2, -0.1)
        a = K.controller_step(*paper[:5], q, q, False, ref, *paper[5:], None)
        b = K.controller_step(*general[:5], q, q, False, ref, *general[5:], True)
        assert a == b == K.STEP_OK
        np.testing.assert_array_equal(paper[7], general[7])  # tau, s, h_hat, K_hat
    np.testing.assert_array_equal(paper[4], general[4])  # the state
    assert np.all(np.isfinite(paper[7][0]))
    # Refused the same way: no hold on the paper's step, and the state untouched.
    before = paper[4].copy()
    bad = np.array([np.nan, 0.0])
    assert K.controller_step(*paper[:5], bad, bad, False, ref, *paper[5:], None) \
        == K.STEP_BAD_MEASUREMENT
    np.testing.assert_array_equal(paper[4], before)


def _callees(general):
    """The compiled functions a fresh compile of the step's body types, for ``general``."""
    fresh = njit(K.controller_step.py_func)
    ctrl = _build("antsm")
    arrays = _arrays(ctrl)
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
    hold's code are never typed (so never compiled) in the paper's step; the general step
    types them (so this test can fail)."""
    left_out = {"_comparison_law", "_comparison_torque", "_observe", "_estimator", "_hold",
                "wrap_angle", "user_bracket"}
    general = _callees(True)
    assert left_out <= general
    paper = _callees(None)
    assert not left_out & paper
    assert {"bracket", "adapt", "_is_finite_vec"} <= paper
