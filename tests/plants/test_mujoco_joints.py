"""MujocoPlant.from_file: the actuated joints by default, limits from the actuators, the rest
locked and said so; the model's integrator and timestep kept. Continuous joints in the
controllers: errors and differences wrap to (-pi, pi]."""

from __future__ import annotations

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.errors import ParameterError

# An arm of two hinges (one continuous) driven by motors, and a target on two slide joints:
# a task model as third-party packages write them (the target is no arm joint).
TASK_MJCF = """
<mujoco model="task">
  <compiler angle="radian"/>
  <option timestep="0.005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="link1">
      <joint name="shoulder" type="hinge" axis="0 -1 0" damping="0.1"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/>
      <body name="link2" pos="0.5 0 0">
        <joint name="elbow" type="hinge" axis="0 -1 0" range="-2 2" limited="true"
               actuatorfrcrange="-7 7" actuatorfrclimited="true"/>
        <inertial pos="0.4 0 0" mass="0.5" diaginertia="1e-3 1e-3 1e-3"/>
      </body>
    </body>
    <body name="target" pos="0.3 0 0.2">
      <joint name="target_x" type="slide" axis="1 0 0" ref="0.1"/>
      <joint name="target_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="1e-4 1e-4 1e-4"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="50" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="elbow" gear="1"/>
  </actuator>
</mujoco>
"""


@pytest.fixture
def task_file(tmp_path):
    pytest.importorskip("mujoco")
    path = tmp_path / "task.xml"
    path.write_text(TASK_MJCF)
    return path


def test_from_file_keeps_the_actuated_joints_and_their_limits(task_file):
    plant = tc.plants.MujocoPlant.from_file(task_file)
    assert plant.n == 2 and plant.joint_names == ("shoulder", "elbow")
    assert plant.locked == ("target_x", "target_z") and plant.selection == "actuated"
    # ctrlrange * gear for the shoulder; the elbow's motor is unlimited, its joint's
    # actuatorfrcrange is not.
    np.testing.assert_array_equal(plant.torque_limit, [50.0, 7.0])
    np.testing.assert_array_equal(plant.joint_limits, [[-np.inf, np.inf], [-2.0, 2.0]])
    # The model's own integrator and timestep, said in the repr with what was locked.
    assert plant.integrator == "IMPLICITFAST"
    assert plant.model.opt.timestep == 0.005
    text = repr(plant)
    assert "integrator='implicitfast', " in text
    assert "joints=['shoulder', 'elbow'] (actuated), lock=['target_x', 'target_z']" in text
    assert ("timestep='model' (0.005 s), integrator from the model, contacts=False, "
            "joint_limits=False)") in text
    # advance takes dt / timestep engine steps, whatever substeps says.
    plant.reset(np.zeros(2))
    plant.advance(0.0, np.zeros(2), 0.02, substeps=10)
    assert plant.time == pytest.approx(0.02) and plant.model.opt.timestep == 0.005
    with pytest.raises(ParameterError, match=r"MujocoPlant.dt must be a whole number of the "
                                             r"model's timestep \(0.005 s\)"):
        plant.advance(0.0, np.zeros(2), 0.012)


def test_from_file_joint_selection_by_name_and_all(task_file):
    plant = tc.plants.MujocoPlant.from_file(task_file, joints=["elbow"])
    assert plant.joint_names == ("elbow",) and plant.selection == "given"
    assert plant.locked == ("shoulder", "target_x", "target_z")
    np.testing.assert_array_equal(plant.torque_limit, [7.0])
    every = tc.plants.MujocoPlant.from_file(task_file, joints="all")
    assert every.n == 4 and every.locked == ()
    # The target's joints have no actuator: no torque limit (what the old default did).
    assert np.all(np.isinf(every.torque_limit[2:]))
    with pytest.raises(ParameterError, match=r"MujocoPlant.joints: no joint named 'elbo'; "
                                             r".*\(did you mean 'elbow'\?\)"):
        tc.plants.MujocoPlant.from_file(task_file, joints=["elbo"])
    with pytest.raises(ParameterError, match=r"MujocoPlant.joints must be one of"):
        tc.plants.MujocoPlant.from_file(task_file, joints="driven")
    # Imposing the integrator and the substep grid is still possible.
    rk4 = tc.plants.MujocoPlant.from_file(task_file, integrator="RK4", timestep=None)
    assert rk4.integrator == "RK4"
    rk4.reset(np.zeros(2))
    rk4.advance(0.0, np.zeros(2), 0.01, substeps=4)
    assert rk4.model.opt.timestep == pytest.approx(0.0025)


def test_locked_target_does_not_move_and_the_arm_matches_the_all_joint_model(task_file):
    arm = tc.plants.MujocoPlant.from_file(task_file)
    every = tc.plants.MujocoPlant.from_file(task_file, joints="all")
    q = np.array([0.3, -0.7])
    # The target is a separate body: locking it leaves the arm's inertia as it was.
    np.testing.assert_allclose(arm.mass_matrix(q), every.mass_matrix(np.r_[q, 0.1, 0.0])[:2, :2],
                               rtol=1e-12)


def test_mujoco_plant_is_exported_lazily():
    import subprocess
    import sys

    code = ("import sys, tdcontrol, tdcontrol.plants as p; assert 'mujoco' not in sys.modules; "
            "assert 'MujocoPlant' in p.__all__")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_continuous_joint_wraps_error_and_difference():
    # The joint reading jumps from just below pi to just above -pi: no motion for a wrapping
    # joint, a 2 pi step for a plain one.
    ref = np.array([[np.pi - 0.01], [0.0], [0.0]])
    before, after = np.array([np.pi - 0.02]), np.array([-np.pi + 0.005])
    wrap = tc.TDC(1, M_bar=1.0, continuous_joints=True)
    plain = tc.TDC(1, M_bar=1.0)
    for ctrl in (wrap, plain):
        ctrl.reset(before)
        ctrl.step(0.0, before, None, ref)
    tau_wrap = wrap.step(0.001, after, None, ref).copy()
    tau_plain = plain.step(0.001, after, None, ref).copy()
    # The same step with an unwrapped reading (pi + 0.005): what the wrapping joint must see.
    unwrapped = tc.TDC(1, M_bar=1.0)
    unwrapped.reset(before)
    unwrapped.step(0.0, before, None, ref)
    tau_true = unwrapped.step(0.001, np.array([np.pi + 0.005]), None, ref).copy()
    np.testing.assert_allclose(tau_wrap, tau_true, rtol=1e-9, atol=1e-9)
    assert abs(tau_plain[0] - tau_true[0]) > 1e3
    assert wrap.params()["continuous_joints"] == [True]
    assert "continuous_joints" not in plain.params()
    with pytest.raises(ParameterError, match=r"TDC.continuous_joints must be None, a bool or "
                                             r"2 bools \(one per joint\), got \[1, 0\]"):
        tc.TDC(2, continuous_joints=[1, 0])


def test_wrap_angle_range():
    from tdcontrol.controllers.kernels import wrap_angle

    for x, want in ((np.pi, np.pi), (-np.pi, np.pi), (1.5 * np.pi, -0.5 * np.pi),
                    (-1.5 * np.pi, 0.5 * np.pi), (0.3, 0.3), (7 * np.pi + 0.1, -np.pi + 0.1)):
        assert wrap_angle(x) == pytest.approx(want, abs=1e-12)
