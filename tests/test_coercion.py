"""Validators never change a value silently: what a float cast would alter (complex numbers,
bools, numeric strings, numbers beyond the float range) is refused in arrays as it is in
scalars, float32 values are read as the decimals they were written as, and user callbacks and
dictionaries that return or lack the wrong thing raise typed errors."""

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tdcontrol as tc
from tdcontrol import _validate as v
from tdcontrol.errors import ParameterError, ParameterTypeError, TdcontrolError
from tdcontrol.trajectories import Trajectory

ARM = tc.TwoLinkArm()
TRAJ = tc.Sinusoid(amplitude=0.1, frequency=0.5, n=2)


@pytest.mark.parametrize(("value", "shown"), [
    ([1.0 + 2.0j, 0.5], "[(1+2j), 0.5]"),
    (np.array([1.0 + 0.0j, 0.5]), "array([1. +0.j, 0.5+0.j])"),
    ([np.True_, 0.5], "[np.True_, 0.5]"),
    ([True, 0.5], "[True, 0.5]"),
    (np.array([True, False]), "array([ True, False])"),
    (["1.5", 0.5], "['1.5', 0.5]"),
    (np.array(["1.5", "2"]), "array(['1.5', '2'], dtype='<U3')"),
    ([None, 0.5], "[None, 0.5]"),
])
def test_per_joint_gains_refuse_what_a_cast_would_change(value, shown):
    with pytest.raises(ParameterTypeError, match="^" + re.escape(
            f"ANTSM.rho1 must be a real number or a vector of real numbers, got {shown}") + "$"):
        tc.ANTSM(2, rho1=value)


@pytest.mark.parametrize("name", ["M_bar", "tau_max"])
def test_matrix_and_limit_arguments_refuse_complex_values(name):
    with pytest.raises(ParameterTypeError, match=f"^ANTSM.{name} must be "):
        tc.ANTSM(2, **{name: [[1.0 + 1j, 0.0], [0.0, 1.0]] if name == "M_bar" else [1j, 1.0]})


def test_scalars_and_arrays_agree():
    """The scalar form of every refused element is refused too, with the same exception."""
    for bad in (1 + 2j, True, np.True_, "1.5", None):
        with pytest.raises(ParameterTypeError):
            v.check_number("X", "y", bad)
        with pytest.raises(ParameterTypeError):
            v.check_array("X", "y", [bad, 1.0], (2,))


def test_integers_beyond_the_float_range_are_parameter_errors():
    with pytest.raises(ParameterError, match=r"^X\.y must hold numbers within the float64 range"):
        v.check_array("X", "y", [10**400, 1.0], (2,))
    with pytest.raises(ParameterError, match=r"^X\.y must be finite, got an integer of 401 "
                       r"digits$"):
        v.check_number("X", "y", -10**400)


def test_float32_values_are_read_as_written():
    assert v.check_number("X", "dt", np.float32(0.001)) == 0.001
    assert v.check_number("X", "dt", np.array(np.float32(0.001))) == 0.001
    assert v.check_array("X", "y", np.float32([0.1, 0.3]), (2,)).tolist() == [0.1, 0.3]
    # The run that used to be refused with "duration must be a whole number of samples".
    ctrl = tc.ANTSM(2, dt=np.float32(0.001), L=np.float32(0.001))
    assert ctrl.dt == 0.001
    res = tc.simulate(ARM, ctrl, TRAJ, duration=np.float32(0.3), dt=np.float32(0.001))
    assert res.ok and res.t.shape == (301,)


@pytest.mark.parametrize(("func", "exc", "message"), [
    (lambda t: "abc", ParameterTypeError, "CallableDisturbance.func(t) must be a real number, "
     "got 'abc'"),
    (lambda t: None, ParameterTypeError, "CallableDisturbance.func(t) must be a real number, "
     "got None"),
    (lambda t: [1j, 0.0], ParameterTypeError, "CallableDisturbance.func(t) must be an array of "
     "real numbers, got [1j, 0.0]"),
    (lambda t: ["1", "2"], ParameterTypeError, "CallableDisturbance.func(t) must be an array of "
     "real numbers, got ['1', '2']"),
    (lambda t: [0.0, 0.0, 0.0], ParameterError, "CallableDisturbance.func(t): expected shape "
     "(2,), got shape (3,)"),
])
def test_a_callable_disturbance_returning_the_wrong_thing_is_a_typed_error(func, exc, message):
    with pytest.raises(exc, match="^" + re.escape(message) + "$"):
        tc.simulate(ARM, tc.ANTSM(2), TRAJ, duration=0.01,
                    disturbance=tc.CallableDisturbance(func))


@pytest.mark.parametrize(("data", "message"), [
    ({"kind": "Sinusoid"}, "Trajectory.from_dict: Sinusoid is missing 'amplitude', 'frequency'; "
     "it needs 'amplitude', 'frequency'"),
    ({"kind": "PiecewiseLinear", "times": [0, 1]}, "Trajectory.from_dict: PiecewiseLinear is "
     "missing 'points'; it needs 'times', 'points'"),
    ({"kind": "SampledTrajectory", "q": [0, 1]}, "Trajectory.from_dict: SampledTrajectory is "
     "missing 't'; it needs 't', 'q'"),
])
def test_from_dict_names_the_missing_keys(data, message):
    with pytest.raises(ParameterError, match="^" + re.escape(message) + "$"):
        Trajectory.from_dict(data)


_element = st.one_of(
    st.floats(), st.integers(min_value=-10**400, max_value=10**400), st.booleans(),
    st.complex_numbers(max_magnitude=10), st.text(max_size=3), st.none(),
    st.just(np.True_), st.just(np.float32(0.1)), st.just(np.int64(3)),
)


@settings(max_examples=300, deadline=None)
@given(value=st.one_of(_element, st.lists(_element, max_size=3),
                       st.lists(st.lists(_element, max_size=3), max_size=3)))
def test_fuzz_validators_return_clean_arrays_or_raise_typed_errors(value):
    try:
        arr = v.check_per_joint("X", "y", value, 2, lo=0.0)
    except TdcontrolError:
        return
    assert arr.dtype == np.float64 and arr.shape == (2,) and np.all(np.isfinite(arr))
    assert np.all(arr >= 0.0)
