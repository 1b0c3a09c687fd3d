"""The compiled MuJoCo closed loop against the stepping loop it replaces: the same bits."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from tdcontrol.cases import scenarios  # noqa: E402
from tdcontrol.controllers import registry  # noqa: E402
from tdcontrol.errors import ParameterError  # noqa: E402
from tdcontrol.plants import mujoco_engine, robots  # noqa: E402
from tdcontrol.signals import MeasurementNoise, SineDisturbance  # noqa: E402
from tdcontrol.simulation import mujoco_loop, simulate  # noqa: E402
from tdcontrol.trajectories import Trajectory  # noqa: E402

pytestmark = pytest.mark.robots

SCENARIO = {"panda": "panda-payload", "ur5": "ur5-tracking"}
SIGNALS = ("t", "q", "dq", "tau", "h", "h_hat", "s", "K_hat", "error")
DT, SUBSTEPS = 1e-3, 10


def _setup(robot, integrator, **plant_options):
    name = SCENARIO[robot]
    st = scenarios.scenario_settings(name)
    plant = robots.load(robot, integrator=integrator, damping=st["Fv"],
                        frictionloss=st["Fc"], **plant_options)
    ctrl = registry.build("antsm", plant.n, dt=DT, L=DT,
                          M_bar=np.asarray(scenarios.scenario_M_bar(name)["M_bar"]),
                          tau_max=plant.torque_limit, **scenarios.scenario_gains(name, "antsm"))
    dist = SineDisturbance(st["disturbance_amplitude"], st["disturbance_frequency"],
                           st["disturbance_phase"])
    return plant, ctrl, scenarios.trajectory(name), dist


def _run(monkeypatch, compiled, robot, integrator, plant_options=None, **run_options):
    """One run on a fresh plant and controller, through the compiled loop or (the engine's
    handles withheld) the stepping loop."""
    plant, ctrl, traj, dist = _setup(robot, integrator, **(plant_options or {}))
    with monkeypatch.context() as patch:
        if not compiled:
            patch.setattr(mujoco_loop, "engine_handles", lambda *args: None)
        run_options.setdefault("disturbance", dist)
        res = simulate(plant, ctrl, traj, dt=DT, substeps=SUBSTEPS, **run_options)
    return res, plant


def _assert_same(a, b):
    """Every logged signal, the status and the message, bit for bit (NaN where NaN)."""
    assert (a.status, a.message) == (b.status, b.message)
    for name in SIGNALS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert np.array_equal(x, y, equal_nan=True), (name, np.nanmax(np.abs(x - y)))


@pytest.mark.parametrize("robot, integrator", [("panda", "Euler"), ("panda", "RK4"),
                                               ("ur5", "Euler"), ("ur5", "RK4"),
                                               ("ur5", "implicitfast")])
def test_compiled_loop_gives_the_stepping_loops_bits(monkeypatch, robot, integrator):
    # Noise through the differences, both delays and the disturbance table: every input the
    # loop handles, on both robots and every integrator branch of the first engine step.
    options = dict(duration=0.08, noise=MeasurementNoise(2e-4, variant="B"), seed=3,
                   measurement_delay=2, actuation_delay=1)
    ours, plant_a = _run(monkeypatch, True, robot, integrator, **options)
    theirs, plant_b = _run(monkeypatch, False, robot, integrator, **options)
    assert ours.settings["loop"] == "engine" and theirs.settings["loop"] == "python"
    # The run went through the compiled entry point that later runs call without numba's
    # dispatcher (this test's first run in a process may have been the one that found it).
    assert len(mujoco_loop._ENTRIES) == 1
    assert ours.ok and np.all(np.isfinite(ours.h)) and np.ptp(ours.q[:, 0]) > 0.0
    _assert_same(ours, theirs)
    # The plant is left as the stepping loop leaves it.
    assert plant_a.time == plant_b.time == pytest.approx(0.08)
    assert np.array_equal(plant_a.q, plant_b.q) and np.array_equal(plant_a.dq, plant_b.dq)
    assert np.array_equal(plant_a.start_accel, plant_b.start_accel)
    assert np.array_equal(plant_a.applied_torque, plant_b.applied_torque)


@pytest.mark.parametrize("velocity, variant", [("measured", "B"), ("difference", "A")])
def test_velocity_sources_and_a_payload_attached_inside_a_sample(monkeypatch, velocity,
                                                                 variant):
    # The payload arrives between the 4th and 5th engine step of sample 30: the loaded model
    # takes over inside the sample, as in the stepping loop's per-step model choice.
    payload = {"payload_mass": 3.0, "payload_time": 0.03045}
    options = dict(duration=0.06, velocity=velocity,
                   noise=MeasurementNoise(1e-4, variant=variant))
    ours, _ = _run(monkeypatch, True, "panda", "Euler", payload, **options)
    theirs, _ = _run(monkeypatch, False, "panda", "Euler", payload, **options)
    _assert_same(ours, theirs)
    unloaded, _ = _run(monkeypatch, True, "panda", "Euler", **options)
    k = 31  # the first sample after the payload is on: it changes the path from there on
    assert np.array_equal(ours.q[:k], unloaded.q[:k])
    assert not np.array_equal(ours.q[k:], unloaded.q[k:])


@pytest.mark.parametrize("signal", ["tau", "q", "dq"])
def test_divergence_keeps_the_same_samples_and_message(monkeypatch, signal):
    # A bound halfway between the signal's largest magnitude in the first sample and in the
    # run: crossed in the middle of it.
    free, _ = _run(monkeypatch, True, "ur5", "Euler", duration=0.2)
    size = np.abs(getattr(free, signal))
    bounds = {f"{signal}_max": 0.5 * (size[1].max() + size.max())}
    ours, _ = _run(monkeypatch, True, "ur5", "Euler", duration=0.2, bounds=bounds)
    theirs, _ = _run(monkeypatch, False, "ur5", "Euler", duration=0.2, bounds=bounds)
    assert ours.status == "diverged" and 1 < ours.t.size < 201
    assert "exceeds the bound" in ours.message
    _assert_same(ours, theirs)


class _BrokenReference(Trajectory):
    """A scenario's reference whose acceleration is NaN from ``t = 5 ms`` on."""

    def __init__(self, inner):
        self.inner, self.n = inner, inner.n

    @property
    def duration(self):
        return self.inner.duration

    def _sample(self, t):
        q, dq, ddq = self.inner.sample(t)
        ddq[t >= 0.005] = np.nan
        return q, dq, ddq

    def to_dict(self):
        return {"kind": "broken"}


def test_a_refused_sample_raises_the_controllers_error(monkeypatch):
    # The controller refuses a non-finite reference (its state unchanged) and both loops raise
    # the controller's own error, naming the sample's time.
    plant, ctrl, traj, _ = _setup("ur5", "Euler")
    errors = []
    for compiled in (True, False):
        with monkeypatch.context() as patch:
            if not compiled:
                patch.setattr(mujoco_loop, "engine_handles", lambda *args: None)
            with pytest.raises(ParameterError) as info:
                simulate(plant, ctrl, _BrokenReference(traj), duration=0.01, dt=DT,
                         substeps=SUBSTEPS)
        errors.append(str(info.value))
    assert errors[0] == errors[1]
    assert "ref must contain only finite numbers" in errors[0] and "t = 0.005 s" in errors[0]


def test_the_stepping_loop_runs_what_the_compiled_loop_does_not_cover(monkeypatch):
    # The model's own timestep: the engine's steps are not the loop's substeps.
    plant, ctrl, traj, dist = _setup("ur5", "Euler")
    model_step = plant.copy(timestep="model")
    model_step.model.opt.timestep = DT / SUBSTEPS
    res = simulate(model_step, ctrl, traj, duration=0.01, dt=DT, substeps=SUBSTEPS)
    assert res.ok and res.settings["loop"] == "python"
    # Contacts on: an engine error they can cause must stay a Python exception.
    res = simulate(plant.copy(contacts=True), ctrl, traj, duration=0.01, dt=DT,
                   substeps=SUBSTEPS)
    assert res.ok and res.settings["loop"] == "python"
    # No engine library reachable (another platform's file name, say).
    monkeypatch.setattr(mujoco_engine, "engine_library", lambda mujoco: None)
    res = simulate(plant, ctrl, traj, duration=0.01, dt=DT, substeps=SUBSTEPS)
    assert res.ok and res.settings["loop"] == "python"


def test_model_based_controllers_step_in_python():
    plant, _, traj, _ = _setup("ur5", "Euler")
    ctrl = registry.build("computed-torque", plant.n, dt=DT, model=plant.nominal())
    assert mujoco_loop.engine_handles(plant, ctrl, DT, SUBSTEPS) is None
    res = simulate(plant, ctrl, traj, duration=0.01, dt=DT, substeps=SUBSTEPS)
    assert res.settings["loop"] == "python"


def test_engine_library_binds_the_bindings_own_engine():
    import mujoco

    lib = mujoco_engine.engine_library(mujoco)
    assert lib is not None and "libmujoco" in lib.path
    assert mujoco_engine.engine_library(mujoco) is lib  # bound once
    # One C step on an MjData moves it exactly as the bindings' mj_step does.
    plant, *_ = _setup("ur5", "Euler")
    m = plant.model
    a, b = mujoco.MjData(m), mujoco.MjData(m)
    for d in (a, b):
        d.qvel[:] = 0.3
        d.qfrc_applied[:] = 2.0
    lib.step(m._address, a._address)
    mujoco.mj_step(m, b)
    assert np.array_equal(a.qpos, b.qpos) and np.array_equal(a.qvel, b.qvel)
    assert not np.array_equal(a.qvel, np.full(m.nv, 0.3))


def test_replay_engine_makes_the_bindings_calls():
    # The benchmark's floor: the same engine steps as mj_step(nstep) from Python, same bits.
    import mujoco

    plant, *_ = _setup("panda", "Euler")
    m, lib = plant.model, mujoco_engine.engine_library(mujoco)
    rng = np.random.default_rng(1)
    path = rng.normal(scale=0.2, size=(2, 5, plant.n))
    applied = rng.normal(scale=3.0, size=(5, plant.n))
    a, b = mujoco.MjData(m), mujoco.MjData(m)
    mujoco_loop.replay_engine(lib.step, m._address, a._address, a.qpos, a.qvel,
                               a.qfrc_applied, path, applied, 4)
    for k in range(5):
        b.qpos[:], b.qvel[:], b.qfrc_applied[:] = path[0, k], path[1, k], applied[k]
        mujoco.mj_step(m, b, nstep=4)
    assert np.array_equal(a.qpos, b.qpos) and np.array_equal(a.qvel, b.qvel)
    assert not np.array_equal(a.qpos, path[0, -1])


def test_bench_times_the_four_sides_of_the_mujoco_row():
    import mujoco

    from tdcontrol.studies import bench

    row = bench._mujoco_pair(mujoco, "ur5-tracking", "Euler", 0.02, 1)
    assert row["loop"] == "engine" and row["robot"] == "ur5"
    for key in ("rtf", "bare_rtf", "engine_rtf", "python_rtf"):
        assert np.isfinite(row[key]) and row[key] > 0.0, key
    assert row["overhead_median"] == pytest.approx(
        row["tdcontrol_s"]["median"] / row["bare_s"]["median"] - 1.0)


def test_runs_in_threads_give_the_serial_bits(monkeypatch):
    # The compiled loop runs without the GIL: two runs on their own plants and controllers at
    # once are each the run made alone.
    import threading

    serial = [_run(monkeypatch, True, robot, "Euler", duration=0.05)[0] for robot in SCENARIO]
    results = {}

    def work(robot):
        results[robot] = _run(monkeypatch, True, robot, "Euler", duration=0.05)[0]

    threads = [threading.Thread(target=work, args=(robot,)) for robot in SCENARIO]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for alone, robot in zip(serial, SCENARIO, strict=True):
        assert results[robot].settings["loop"] == "engine"
        _assert_same(results[robot], alone)


def test_a_progress_display_gets_the_stepping_loops_calls_and_the_same_bits(monkeypatch):
    # With a progress callback the compiled loop runs in pieces of PROGRESS_CHUNK samples,
    # resuming from its state: the same calls as the stepping loop and the same numbers.
    calls = {True: [], False: []}
    runs = {}
    for compiled in (True, False):
        runs[compiled], _ = _run(monkeypatch, compiled, "ur5", "Euler", duration=0.25,
                                 noise=MeasurementNoise(1e-4, variant="B"),
                                 measurement_delay=3, actuation_delay=2,
                                 progress=lambda done, total, c=compiled:
                                 calls[c].append((done, total)))
    assert calls[True] == calls[False] == [(0, 251), (100, 251), (200, 251), (251, 251)]
    _assert_same(runs[True], runs[False])
    whole, _ = _run(monkeypatch, True, "ur5", "Euler", duration=0.25,
                    noise=MeasurementNoise(1e-4, variant="B"), measurement_delay=3,
                    actuation_delay=2)
    _assert_same(runs[True], whole)
