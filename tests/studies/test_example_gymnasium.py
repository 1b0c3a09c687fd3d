"""The example that drives gymnasium's Reacher-v5 through Controller.step in gymnasium's loop."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.robots

pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "gymnasium_reacher.py"


def _example():
    spec = importlib.util.spec_from_file_location("gymnasium_reacher", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reacher_tracks_in_gymnasiums_loop_and_matches_our_simulation_of_its_model():
    import gymnasium as gym

    import tdcontrol as tc

    out = _example().run("antsm", seconds=4.0)
    assert np.all(out["rmse_after_1s"] < np.deg2rad(1.0))
    assert out["saturation"] == 0.0
    # The same model file, integrator and timestep in tdcontrol's own stepping loop give the
    # same run: gymnasium's actuators apply gear * ctrl, our plant writes it to qfrc_applied
    # (the action goes through float32, hence not bit for bit).
    env = gym.make("Reacher-v5")
    path = env.unwrapped.fullpath
    env.close()
    plant = tc.plants.MujocoPlant.from_file(path)
    ctrl = tc.ANTSM(2, dt=0.02, M_bar=out["M_bar"], tau_max=[200.0, 200.0],
                    continuous_joints=[True, False])
    from tdcontrol.studies.design import default_trajectory

    res = tc.simulate(plant, ctrl, default_trajectory(plant), duration=4.0, dt=0.02)
    np.testing.assert_allclose(res.q, out["result"].q, atol=1e-6, rtol=0)
    assert np.max(np.abs(res.q - out["result"].q)) > 0.0  # really two simulators
