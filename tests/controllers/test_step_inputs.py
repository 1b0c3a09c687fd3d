"""Controller.step at its boundary: whatever a real-time loop hands it, the step either gives a
finite torque, or holds the last one, or raises a typed error, and in every case leaves no
non-finite value in the controller's state (a bad sample must never poison later ones)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tdcontrol.controllers import ANTSM, CNTSM, NTSM, TDC
from tdcontrol.controllers import kernels as K
from tdcontrol.errors import MeasurementError, ParameterError, ParameterTypeError, TdcontrolError

LAWS = (ANTSM, CNTSM, NTSM, TDC)
ZERO_REF = np.zeros((3, 2))


def started(cls, policy="raise"):
    """A controller that has taken two ordinary steps (so its history is not trivial)."""
    ctrl = cls(2, on_bad_measurement=policy)
    ctrl.reset(np.zeros(2))
    ctrl.step(0.0, np.array([0.001, -0.002]), None, ZERO_REF)
    ctrl.step(0.001, np.array([0.002, -0.001]), None, ZERO_REF)
    return ctrl


def state_is_finite(ctrl):
    """Every state row that holds a number by design is finite (``s`` and ``h_hat`` rows may
    be NaN by design for laws without them)."""
    rows = [K.ROW_Q_PREV, K.ROW_DQ_PREV, K.ROW_DDQ_FILT, K.ROW_K_HAT, K.ROW_TAU, K.ROW_META]
    rows += list(range(K.ROW_HIST, ctrl.state.shape[0]))
    if ctrl.law != K.LAW_TDC:
        rows.append(K.ROW_S)
    return bool(np.all(np.isfinite(ctrl.state[rows])))


@pytest.mark.parametrize("cls", LAWS)
def test_non_finite_reference_is_refused_with_the_state_untouched(cls):
    ctrl = started(cls)
    before = ctrl.state.copy()
    bad = ZERO_REF.copy()
    bad[2, 1] = np.inf
    with pytest.raises(ParameterError, match=rf"^{cls.__name__}\.step: ref must contain only "
                       r"finite numbers, got array of shape \(3, 2\) \[0, 0, 0, 0, 0, inf\] "
                       r"at t = 0\.002 s; the state is unchanged"):
        ctrl.step(0.002, np.zeros(2), None, bad)
    np.testing.assert_array_equal(ctrl.state, before)
    assert np.all(np.isfinite(ctrl.step(0.003, np.zeros(2), None, ZERO_REF)))


@pytest.mark.parametrize("cls", LAWS)
def test_non_finite_reference_is_held_under_the_hold_policy(cls):
    ctrl = started(cls, "hold")
    last = ctrl.tau.copy()
    bad = ZERO_REF.copy()
    bad[0, 0] = np.nan
    tau = ctrl.step(0.002, np.zeros(2), None, bad)
    np.testing.assert_array_equal(tau, last)
    assert ctrl.bad_measurements == 1
    assert state_is_finite(ctrl)


@pytest.mark.parametrize("cls", (ANTSM, CNTSM, NTSM))
def test_a_huge_finite_measurement_does_not_poison_the_state(cls):
    # 1e300 rad over one sample overflows |de|^a in eq. (7): before, s and every later torque
    # became non-finite until reset().
    ctrl = started(cls)
    before = ctrl.state.copy()
    with pytest.raises(MeasurementError, match=r"drives the law out of floating-point range .*"
                       "the state is unchanged"):
        ctrl.step(0.002, np.array([1e300, 0.0]), None, ZERO_REF)
    np.testing.assert_array_equal(ctrl.state, before)
    tau = ctrl.step(0.002, np.array([0.003, 0.0]), None, ZERO_REF)
    assert np.all(np.isfinite(tau)) and state_is_finite(ctrl)


@pytest.mark.parametrize("cls", (ANTSM, CNTSM, NTSM))
def test_a_huge_finite_measurement_is_held_under_the_hold_policy(cls):
    ctrl = started(cls, "hold")
    last = ctrl.tau.copy()
    tau = ctrl.step(0.002, np.array([1e300, 0.0]), None, ZERO_REF)
    np.testing.assert_array_equal(tau, last)
    assert ctrl.bad_measurements == 1 and state_is_finite(ctrl)


def test_a_huge_measured_velocity_is_undone_as_well():
    ctrl = started(ANTSM)
    before = ctrl.state.copy()
    with pytest.raises(MeasurementError):
        ctrl.step(0.002, np.zeros(2), np.array([0.0, -1e300]), ZERO_REF)
    np.testing.assert_array_equal(ctrl.state, before)


@pytest.mark.parametrize(("ref", "exc", "message"), [
    (5, ParameterTypeError, "ANTSM.ref must be an array of shape (3, 2) or 3 arrays "
     "(q_d, dq_d, ddq_d), got 5"),
    ("abc", ParameterTypeError, "ANTSM.ref must be an array of shape (3, 2) or 3 arrays "
     "(q_d, dq_d, ddq_d), got 'abc'"),
    ([np.zeros(2)] * 2, ParameterError, "ANTSM.ref must hold 3 arrays (q_d, dq_d, ddq_d), got 2"),
    ([np.zeros(2), np.zeros(2), ["a", "b"]], ParameterTypeError,
     "ANTSM.ddq_d must be an array of real numbers, got ['a', 'b']"),
    (np.zeros((3, 2), dtype=complex), ParameterTypeError,
     "ANTSM.ref must be an array of real numbers, got array"),
])
def test_wrong_reference_types_raise_typed_errors(ref, exc, message):
    ctrl = started(ANTSM)
    before = ctrl.state.copy()
    with pytest.raises(exc) as info:
        ctrl.step(0.002, np.zeros(2), None, ref)
    assert str(info.value).startswith(message)
    np.testing.assert_array_equal(ctrl.state, before)


@pytest.mark.parametrize(("q", "message"), [
    ("ab", "ANTSM.q_meas must be an array of real numbers, got 'ab'"),
    ([1 + 1j, 0.0], "ANTSM.q_meas must be an array of real numbers, got [(1+1j), 0.0]"),
    ([True, False], "ANTSM.q_meas must be an array of real numbers, got [True, False]"),
    (["0.1", "0.2"], "ANTSM.q_meas must be an array of real numbers, got ['0.1', '0.2']"),
    (np.array([True, False]), "ANTSM.q_meas must be an array of real numbers, got "
     "array([ True, False])"),
])
def test_measurements_that_a_float_cast_would_change_are_refused(q, message):
    ctrl = started(ANTSM)
    before = ctrl.state.copy()
    with pytest.raises(ParameterTypeError) as info:
        ctrl.step(0.002, q, None, ZERO_REF)
    assert str(info.value) == message
    np.testing.assert_array_equal(ctrl.state, before)


def test_ordinary_steps_still_return_the_law():
    """The guard must not change the numbers: a guarded step equals the bare kernel's."""
    ctrl = started(ANTSM)
    twin = started(ANTSM)
    q = np.array([0.01, -0.02])
    tau = ctrl.step(0.002, q, None, ZERO_REF).copy()
    code = K.controller_step(twin.icfg, twin.fcfg, twin.gains, twin.M_bar, twin.state, q,
                             np.zeros(2), False, ZERO_REF, twin._M_model, twin._b_model,
                             twin._out, twin._work, True)
    assert code == K.STEP_OK
    np.testing.assert_array_equal(tau, twin.tau)
    np.testing.assert_array_equal(ctrl.state, twin.state)


_number = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([1e300, -1e300, 1e308, 1e-308, 0.0, -0.0, 1e154, 1e200]),
)
_vector = st.lists(_number, min_size=2, max_size=2).map(np.array)


@settings(max_examples=300, deadline=None)
@given(cls=st.sampled_from(LAWS), policy=st.sampled_from(("raise", "hold")),
       samples=st.lists(st.tuples(_vector, st.one_of(st.none(), _vector),
                                  st.lists(_number, min_size=6, max_size=6)),
                        min_size=1, max_size=6))
@pytest.mark.slow
def test_fuzz_no_input_leaves_a_non_finite_state(cls, policy, samples):
    ctrl = started(cls, policy)
    for k, (q, dq, ref) in enumerate(samples):
        ref = np.array(ref).reshape(3, 2)
        before = ctrl.state.copy()
        try:
            tau = ctrl.step(0.002 + k * 1e-3, q, dq, ref)
        except TdcontrolError:
            np.testing.assert_array_equal(ctrl.state, before)
        else:
            assert np.all(np.isfinite(tau))
        assert state_is_finite(ctrl)
    assert math.isfinite(ctrl.bad_measurements)


@pytest.mark.parametrize("policy", ["raise", "hold"])
def test_task_space_controllers_refuse_or_hold_a_non_finite_task_reference(policy):
    from tdcontrol.controllers.task_space import TaskSpaceANTSM
    from tdcontrol.kinematics import TwoLinkKinematics

    ctrl = TaskSpaceANTSM(TwoLinkKinematics(), on_bad_measurement=policy)
    q = np.array([0.3, 0.4])
    x = ctrl.kinematics.position(q)
    ref = np.stack([x, np.zeros(3), np.zeros(3)])
    ctrl.reset(q)
    ctrl.step(0.0, q, None, ref)
    before = (ctrl.state.copy(), ctrl.K_hat.copy(), ctrl.s.copy(), ctrl.tau.copy())
    bad = ref.copy()
    bad[0, 0] = np.nan
    if policy == "raise":
        with pytest.raises(ParameterError, match=r"^TaskSpaceANTSM\.step: ref must contain "
                           r"only finite numbers"):
            ctrl.step(0.001, q, None, bad)
    else:
        np.testing.assert_array_equal(ctrl.step(0.001, q, None, bad), before[3])
        assert ctrl.bad_measurements == 1
    np.testing.assert_array_equal(ctrl.state[:K.ROW_META],
                                  before[0][:K.ROW_META])
    np.testing.assert_array_equal(ctrl.K_hat, before[1])
    np.testing.assert_array_equal(ctrl.s, before[2])
    assert np.all(np.isfinite(ctrl.step(0.002, q, None, ref)))


@pytest.mark.parametrize("policy", ["raise", "hold"])
def test_a_non_finite_first_sample_is_a_bad_measurement_and_the_next_finite_one_starts(policy):
    """As the exported C does: a NaN first sample is refused with a MeasurementError (not a
    parameter error of reset), leaves the controller unstarted, and the first finite sample
    starts it exactly as a fresh controller would."""
    from tdcontrol.errors import MeasurementError

    ref = np.zeros((3, 2))
    ctrl = ANTSM(2, on_bad_measurement=policy)
    with pytest.raises(MeasurementError, match="first measurement"):
        ctrl.step(0.0, np.array([np.nan, 0.0]), None, ref)
    fresh = ANTSM(2, on_bad_measurement=policy)
    q = np.array([0.1, -0.2])
    np.testing.assert_array_equal(ctrl.step(0.0, q, None, ref).copy(),
                                  fresh.step(0.0, q, None, ref).copy())
