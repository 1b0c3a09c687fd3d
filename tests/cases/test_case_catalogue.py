"""The one case catalogue: ``tdcontrol.cases.load(name, controller, **overrides)`` and
``tdcontrol.cases.available(tag=None)`` over the paper's cases, the Cartesian case and the
robot scenarios; a loaded case runs the case's own function, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tdcontrol import cases
from tdcontrol.cases import paper, scenarios, task_space
from tdcontrol.errors import ParameterError
from tdcontrol.simulation import Result

#: The catalogue's order, pinned: it is the order listings and documents show.
NAMES = ("case1", "case2", "case2-noiseB", "case3", "case1-cartesian", "panda-payload",
         "ur5-tracking", "iiwa-tracking", "panda-circle")


def assert_same_result(a: Result, b: Result) -> None:
    """Every field equal, bit for bit (NaN where NaN), but the wall time."""
    for f in dataclasses.fields(Result):
        if f.name == "wall_time":
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), f.name
        else:
            assert x == y, f.name


# -- metadata -------------------------------------------------------------------------------------

def test_the_catalogue_lists_every_case_in_a_fixed_order():
    assert cases.available() == NAMES
    assert cases.available(tag="paper") == ("case1", "case2", "case2-noiseB", "case3")
    assert cases.available(tag="task-space") == ("case1-cartesian", "panda-circle")
    assert cases.available(tag="robot") == cases.available(tag="mujoco") == (
        "panda-payload", "ur5-tracking", "iiwa-tracking", "panda-circle")
    assert cases.available(tag="noise") == ("case2", "case2-noiseB", "ur5-tracking",
                                            "iiwa-tracking")
    assert set(cases.available(tag="robot")) == set(scenarios.available())
    # What ``tdcontrol reproduce`` (``--robots``) runs.
    assert cases.available(tag="study") == (
        "case1", "case2", "case2-noiseB", "case3", *scenarios.SCENARIOS,
        *scenarios.TASK_SCENARIOS)


@pytest.mark.parametrize("name", NAMES)
def test_every_entry_loads_with_each_of_its_controllers(name):
    first = cases.load(name, "antsm")
    assert first.controllers
    for controller in first.controllers:
        case = cases.load(name, controller)
        assert isinstance(case, cases.Case)
        assert case.name == name and case.controller == controller
        assert case.tags and all(t in cases.catalogue.TAGS for t in case.tags)
        assert case.title and case.controllers == first.controllers
    joint = "joint-space" in first.tags
    assert joint != ("task-space" in first.tags)
    expected = {"case1-cartesian": task_space.CARTESIAN_CONTROLLERS,
                "panda-circle": task_space.PANDA_CIRCLE_CONTROLLERS}.get(name, paper.CONTROLLERS)
    assert first.controllers == expected


def test_a_case_is_frozen_and_its_overrides_read_only():
    case = cases.load("case2-noiseB", "cntsm", duration=0.5, rho1=3.0)
    assert dict(case.overrides) == {"noise_variant": "B", "duration": 0.5, "rho1": 3.0}
    assert dict(cases.load("case1", "tdc").overrides) == {}
    assert dict(cases.load("case2", "tdc").overrides) == {"noise_variant": "A"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        case.controller = "antsm"
    with pytest.raises(TypeError):
        case.overrides["duration"] = 1.0
    assert case == cases.load("case2-noiseB", "cntsm", duration=0.5, rho1=3.0)
    assert case.paper_case == 2 and case.joints == 2


def test_a_case_has_typed_frozen_settings_with_a_mapping_view():
    case = cases.load("case2-noiseB", "cntsm", duration=0.5, rho1=3.0)
    s = case.settings
    assert isinstance(s, cases.PaperSettings)
    assert s == paper.case_settings(2, noise_variant="B", duration=0.5)
    assert (s.duration, s.noise_variant, s.dt, s.substeps) == (0.5, "B", 1e-3, 10)
    assert s["noise_variant"] == "B" and dict(s) == s.as_dict()
    assert "measurement_delay" not in s and s.delays == {}
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.duration = 1.0
    with pytest.raises(TypeError):
        s["duration"] = 1.0
    assert cases.load("case1-cartesian", "tdc").settings == paper.case_settings(1)


def test_settings_replace_checks_the_names():
    s = paper.case_settings(1)
    assert s.replace(duration=2.0, measurement_delay=1).delays == {"measurement_delay": 1}
    assert s.duration == 15.0                             # unchanged: a new object came back
    with pytest.raises(ParameterError) as exc:
        s.replace(durations=2.0)
    assert exc.value.name == "durations" and exc.value.value == 2.0
    assert str(exc.value).startswith("PaperSettings.replace: unknown setting 'durations' "
                                     "(given 2); valid: duration, dt, ")
    assert "(did you mean 'duration'?)" in str(exc.value)
    with pytest.raises(ParameterError, match=r"PaperSettings.replace.noise_variant must be one "
                                             r"of 'A', 'B', got 'C'"):
        s.replace(noise_variant="C")


def test_case_replace_adds_overrides_checked_as_load():
    case = cases.load("case2-noiseB", "antsm", duration=0.5)
    shorter = case.replace(duration=0.2, eta=30.0)
    assert dict(shorter.overrides) == {"noise_variant": "B", "duration": 0.2, "eta": 30.0}
    assert shorter.settings.duration == 0.2 and case.settings.duration == 0.5
    with pytest.raises(ParameterError, match="must be 'B'"):
        case.replace(noise_variant="A")


def test_the_catalogue_queries():
    assert cases.catalogue.controllers("panda-circle") == task_space.PANDA_CIRCLE_CONTROLLERS
    assert cases.catalogue.joints("panda-payload") == 7
    assert cases.catalogue.joints("ur5-tracking") == 6
    assert cases.catalogue.paper_case("case2-noiseB") == 2
    assert cases.catalogue.paper_case("panda-payload") is None
    assert cases.catalogue.override_names("panda-payload") == tuple(sorted(scenarios.OVERRIDES))
    assert "m2" in cases.catalogue.override_names("case1")
    with pytest.raises(ParameterError, match="cases.joints.name must be one of"):
        cases.catalogue.joints("case9")


@pytest.mark.robots
def test_a_robot_case_has_scenario_settings():
    case = cases.load("panda-payload", "tdc", duration=0.5, Fc=0.5)
    s = case.settings
    assert isinstance(s, cases.ScenarioSettings)
    assert s == scenarios.scenario_settings("panda-payload", duration=0.5, Fc=0.5)
    assert s.Fc == (0.5,) * 7 and s["Fc"] == [0.5] * 7 and s.payload_mass == 2.0
    assert s.replace(seed=3).seed == 3 and s.replace(seed=3).scenario == "panda-payload"
    with pytest.raises(ParameterError, match=r"^ScenarioSettings.replace.payload_mass must be "
                                             r">= 0, got -1"):
        s.replace(payload_mass=-1.0)
    circle = cases.load("panda-circle", "antsm", radius=0.1).settings
    assert circle.payload_mass == 2.0 and circle.scenario == task_space.BASE_SCENARIO


# -- runs ------------------------------------------------------------------------------------------

def test_a_paper_case_runs_as_paper_run_bit_for_bit():
    case = cases.load("case2-noiseB", "antsm", duration=0.5, seed=3)
    assert_same_result(case.run(), paper.run(2, "antsm", noise_variant="B", duration=0.5,
                                             seed=3))
    # case2 is variant A, as paper.run's default; run() overrides are merged in.
    assert_same_result(cases.load("case2", "tdc").run(duration=0.3),
                       paper.run(2, "tdc", duration=0.3))


def test_the_cartesian_case_runs_as_run_cartesian():
    case = cases.load("case1-cartesian", "ntsm", duration=0.3)
    assert_same_result(case.run(), task_space.run_cartesian(1, "ntsm", duration=0.3))


@pytest.mark.robots
def test_a_robot_scenario_runs_as_run_scenario():
    case = cases.load("panda-payload", "tdc", duration=0.05)
    assert_same_result(case.run(), scenarios.run_scenario("panda-payload", "tdc",
                                                          duration=0.05))


@pytest.mark.robots
def test_the_task_space_scenario_runs_as_run_panda_circle():
    case = cases.load("panda-circle", "antsm-joint", duration=0.05)
    assert_same_result(case.run(), task_space.run_panda_circle("antsm-joint", duration=0.05))


# -- errors ----------------------------------------------------------------------------------------

def test_an_unknown_case_names_the_parameter_the_value_and_the_choices():
    with pytest.raises(ParameterError) as exc:
        cases.load("case4", "antsm")
    assert exc.value.name == "name" and exc.value.value == "case4"
    assert str(exc.value).startswith("cases.load.name must be one of 'case1', 'case2', ")
    assert "'panda-circle'" in str(exc.value) and "got 'case4'" in str(exc.value)


def test_an_unknown_controller_or_override_is_refused_at_load():
    with pytest.raises(ParameterError, match=r"^cases.load\('case1-cartesian'\).controller "
                                             r"must be one of 'antsm', 'cntsm', 'ntsm', 'tdc', "
                                             r"got 'computed-torque'") as exc:
        cases.load("case1-cartesian", "computed-torque")
    assert exc.value.name == "controller"
    with pytest.raises(ParameterError, match="'antsm-joint'"):
        cases.load("case1", "antsm-joint")
    with pytest.raises(ParameterError, match="unknown override 'durations'") as exc:
        cases.load("case1", "antsm", durations=1.0)
    assert exc.value.name == "durations"
    with pytest.raises(ParameterError, match="override 'eta' does not apply to 'cntsm'"):
        cases.load("case3", "cntsm", eta=1.0)
    with pytest.raises(ParameterError, match="override 'eta' does not apply to 'tdc'"):
        cases.load("panda-payload", "tdc", eta=1.0)
    with pytest.raises(ParameterError, match="unknown override 'kp'"):
        cases.load("case1-cartesian", "antsm", kp=3.0)
    with pytest.raises(ParameterError, match="unknown override 'noise_sigma'"):
        cases.load("panda-circle", "antsm", noise_sigma=1e-3)


def test_what_a_case_fixes_cannot_be_overridden():
    with pytest.raises(ParameterError, match=r"^cases.load\('case2-noiseB'\).noise_variant "
                                             r"must be 'B': case 'case2-noiseB' fixes it"):
        cases.load("case2-noiseB", "antsm", noise_variant="A")
    case = cases.load("case2", "antsm", noise_variant="A")
    with pytest.raises(ParameterError, match="must be 'A'"):
        case.run(noise_variant="B")


def test_an_unknown_tag_lists_the_tags():
    with pytest.raises(ParameterError, match=r"^cases.available.tag must be one of 'paper', ") \
            as exc:
        cases.available(tag="robots")
    assert exc.value.name == "tag" and "did you mean 'robot'?" in str(exc.value)
