"""Meta-tests of the public API: every name exists, is documented, and rejects unknown keywords."""

import inspect

import pytest

import tdcontrol as tc


def test_every_public_name_imports_and_is_documented():
    for name in tc.__all__:
        obj = getattr(tc, name)
        if name.startswith("__"):
            continue
        assert inspect.getdoc(obj), f"tdcontrol.{name} has no docstring"


CALLABLES = [tc.ANTSM, tc.CNTSM, tc.NTSM, tc.TDC, tc.TwoLinkArm, tc.SineDisturbance,
             tc.MeasurementNoise, tc.simulate, tc.paper.run]


@pytest.mark.parametrize("func", CALLABLES, ids=lambda f: f.__name__)
def test_unknown_keywords_are_rejected(func):
    with pytest.raises((TypeError, ValueError)):
        if func is tc.simulate:
            func(tc.TwoLinkArm(), tc.ANTSM(2), tc.paper.trajectory(1), duration=0.01, bogus=1)
        elif func is tc.paper.run:
            func(1, "antsm", bogus=1)
        else:
            func(bogus=1)


def test_version_is_set():
    assert tc.__version__ and tc.__version__[0].isdigit()
