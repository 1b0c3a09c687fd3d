"""The robot registry: loading Panda, UR5 and iiwa, and the errors without the extra."""

from __future__ import annotations

import importlib
import importlib.metadata
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from tdcontrol import robots
from tdcontrol.errors import MissingDependency, ParameterError
from tdcontrol.plants import robots as plant_robots

pytestmark = pytest.mark.robots

HINT = "pip install 'tdcontrol[robots]'"


def test_available_lists_the_three_arms():
    names = robots.available()
    assert {"panda", "ur5", "iiwa"} <= set(names)
    for name in names:
        entry = robots.info(name)
        assert entry.name == name
        assert len(entry.home) == entry.n


def test_unknown_robot_suggests_closest():
    with pytest.raises(ParameterError, match=r"robots.load.name must be one of .*'panda'.*"
                                             r"did you mean 'panda'"):
        robots.load("pandas")
    with pytest.raises(ParameterError, match="did you mean 'iiwa'"):
        robots.info("iwa")


def test_iiwa_urdf_is_well_formed():
    root = ET.fromstring(robots.iiwa14_urdf())
    masses = [float(m.get("value")) for m in root.iter("mass")]
    assert sum(masses) == pytest.approx(30.61)
    efforts = [float(lim.get("effort")) for lim in root.iter("limit")]
    assert efforts == [320, 320, 176, 176, 110, 40, 40]


# ------------------------------------------------------------------------------------------
# without the optional dependencies


def test_modules_import_without_mujoco(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    # Fresh imports of the two modules, undone afterwards (modules and package attributes) so
    # that other tests keep the originals.
    for parent, child in (("tdcontrol", "robots"), ("tdcontrol.plants", "mujoco")):
        monkeypatch.delitem(sys.modules, f"{parent}.{child}", raising=False)
        package = importlib.import_module(parent)
        if hasattr(package, child):
            monkeypatch.setattr(package, child, getattr(package, child))
    plants_mujoco = importlib.import_module("tdcontrol.plants.mujoco")
    robots_mod = importlib.import_module("tdcontrol.robots")
    assert "panda" in robots_mod.available()
    with pytest.raises(MissingDependency) as err:
        robots_mod.load("panda")
    assert HINT in str(err.value)
    assert isinstance(err.value, ImportError)
    with pytest.raises(MissingDependency, match=r"pip install 'tdcontrol\[robots\]'"):
        plants_mujoco.MujocoPlant("<mujoco/>")
    # The name check still comes first.
    with pytest.raises(ParameterError):
        robots_mod.load("nope")


def _hide_example_robot_data(monkeypatch):
    def not_found(name):
        if name == "example-robot-data":
            raise importlib.metadata.PackageNotFoundError(name)
        return original(name)

    original = importlib.metadata.distribution
    monkeypatch.setattr(importlib.metadata, "distribution", not_found)
    kept = [p for p in sys.path if not (Path(p) / plant_robots._ERD_ROBOTS).is_dir()]
    monkeypatch.setattr(sys, "path", kept)


def test_missing_example_robot_data(monkeypatch):
    pytest.importorskip("mujoco")
    _hide_example_robot_data(monkeypatch)
    with pytest.raises(MissingDependency) as err:
        robots.load("ur5")
    assert HINT in str(err.value)
    assert "example-robot-data" in str(err.value)
    # The iiwa is built in and needs only MuJoCo.
    assert robots.load("iiwa").n == 7


# ------------------------------------------------------------------------------------------
# loading


@pytest.fixture(scope="module", params=["panda", "ur5", "iiwa"])
def robot(request):
    pytest.importorskip("mujoco")
    return robots.load(request.param)


EXPECTED_N = {"panda": 7, "ur5": 6, "iiwa": 7}


def test_load(robot):
    n = EXPECTED_N[robot.name]
    assert robot.n == n
    assert len(robot.joint_names) == n
    assert robot.flange == robots.info(robot.name).flange
    lim = robot.torque_limit
    assert lim.shape == (n,)
    assert np.all(np.isfinite(lim)) and np.all(lim > 0)
    rng = np.random.default_rng(0)
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    assert np.all(lo < hi)
    for q in [np.asarray(robot.home)] + [rng.uniform(lo, hi) for _ in range(20)]:
        M = robot.mass_matrix(q)
        assert M.shape == (n, n)
        assert np.all(np.isfinite(M))
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0
        b = robot.bias(q, rng.normal(size=n))
        assert b.shape == (n,) and np.all(np.isfinite(b))
    # Gravity is on: the shoulder of each arm carries a load at home.
    assert np.max(np.abs(robot.gravity(robot.home))) > 1.0


def test_panda_fingers_locked():
    pytest.importorskip("mujoco")
    panda = robots.load("panda")
    assert all(not j.startswith("panda_finger") for j in panda.joint_names)
    # Hand and fingers are kept as welded masses (0.73 + 2 x 0.015 kg).
    names = [panda.model.body(i).name for i in range(panda.model.nbody)]
    assert "panda_leftfinger" in names
    np.testing.assert_allclose(panda.torque_limit, [87, 87, 87, 87, 12, 12, 12])


def test_gravity_compensation_holds_still(robot):
    # tau = C dq + G from the engine's own bias forces, sampled every 1 ms and held: q stays put.
    q0 = np.asarray(robot.home, dtype=float)
    robot.reset(q0, np.zeros(robot.n))
    q, dq = robot.q, robot.dq
    worst = 0.0
    for k in range(1000):
        q, dq = robot.advance(k * 1e-3, robot.bias(q, dq), 1e-3, 5, None)
        worst = max(worst, float(np.max(np.abs(q - q0))))
    assert worst < 1e-6


def test_without_compensation_the_arm_falls(robot):
    robot.reset(np.asarray(robot.home, dtype=float))
    q, _ = robot.advance(0.0, np.zeros(robot.n), 0.2, 100)
    assert np.max(np.abs(q - robot.home)) > 1e-3


def test_load_options_pass_through():
    pytest.importorskip("mujoco")
    ur5 = robots.load("ur5", damping=2.0, frictionloss=[1, 1, 1, 0.5, 0.5, 0.5],
                      payload_mass=1.5, payload_time=0.5)
    np.testing.assert_allclose(ur5.damping, 2.0)
    np.testing.assert_allclose(ur5.frictionloss, [1, 1, 1, 0.5, 0.5, 0.5])
    q = np.asarray(ur5.home)
    assert ur5.mass_matrix(q, t=1.0)[0, 0] > ur5.mass_matrix(q, t=0.0)[0, 0]
    with pytest.raises(ParameterError, match="unknown option 'payload'.*did you mean"):
        robots.load("ur5", payload=1.0)
