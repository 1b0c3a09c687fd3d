"""The real-time loop check: structure, the JSON document and the errors (never its timings)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import plotting
from tdcontrol.controllers import kernels as K
from tdcontrol.deploy import RtCheckResult, rt_check
from tdcontrol.errors import ParameterError, ParameterTypeError


def test_a_short_run_completes_and_reports_every_sample():
    r = rt_check("ntsm", n=2, rate=1000.0, duration=0.03)
    assert isinstance(r, RtCheckResult) and r.status == "ok"
    assert (r.controller, r.plant, r.n, r.samples) == ("ntsm", "two-link", 2, 30)
    assert r.period_us.shape == (29,) and r.step_us.shape == (30,)
    assert r.cycle_us.shape == (30,) and r.late_us.shape == (30,)
    # Structure, not speed: durations are positive, the cycle contains the step, and a
    # wake-up never comes before its deadline (the loop spins until it).
    assert np.all(r.step_us > 0) and np.all(r.cycle_us >= r.step_us)
    assert np.all(r.late_us >= 0)
    assert 0 <= r.missed <= r.samples


@pytest.mark.parametrize("name", ["pid", "tde-sta"])
def test_the_exported_baselines_run_by_name(name):
    """Every controller the C export writes runs here by name (PID without a TDE delay)."""
    r = rt_check(name, n=2, rate=1000.0, duration=0.02)
    assert r.status == "ok" and (r.controller, r.samples) == (name, 20)


def test_json_document_has_the_keys_of_the_issue():
    doc = json.loads(rt_check("tdc", rate=500.0, duration=0.01).to_json())
    for key in ("period_us", "step_us"):
        assert set(doc[key]) == {"p50", "p99", "p99.9", "max"}
        assert doc[key]["p50"] <= doc[key]["p99"] <= doc[key]["p99.9"] <= doc[key]["max"]
    assert isinstance(doc["missed"], int)
    assert doc["rate_hz"] == 500.0 and doc["samples"] == 5 and doc["controller"] == "tdc"


@pytest.mark.slow
def test_realtime_request_is_granted_or_explained():
    r = rt_check("antsm", rate=1000.0, duration=0.005, realtime=True)
    if not r.sched_fifo:
        assert any("SCHED_FIFO" in note for note in r.notes)
    if not r.mlock:
        assert any("mlockall" in note for note in r.notes)
    assert "SCHED_FIFO: " in r.text() and "deadline misses" in r.text()


def test_a_controller_object_is_run_as_given():
    ctrl = tc.ANTSM(2, dt=0.002, L=0.002, switching="sign")
    r = rt_check(ctrl, rate=500.0, duration=0.01)
    assert r.controller == "antsm" and r.samples == 5
    # That very object ran the loop: reset before it, then one step per sample.
    assert ctrl.state[K.ROW_META, 0] == 5 and np.all(np.isfinite(ctrl.K_hat))


@pytest.mark.robots
def test_seven_joints_run_on_the_panda():
    pytest.importorskip("mujoco")
    r = rt_check("antsm", n=7, rate=1000.0, duration=0.01)
    assert (r.plant, r.n, r.samples) == ("panda", 7, 10)


def test_histogram_figure_has_both_panels(tmp_path):
    r = rt_check("cntsm", rate=1000.0, duration=0.02)
    fig = plotting.rt_check_figure(r)
    axes = fig.get_axes()
    assert [ax.get_xlabel() for ax in axes] == ["loop period [us]",
                                                "Controller.step latency [us]"]
    assert any(text.get_text().startswith("p99.9") for text in axes[1].get_legend().get_texts())
    with pytest.raises(ParameterTypeError, match="rt_check_figure.result must be an "
                                                 "RtCheckResult, got dict"):
        plotting.rt_check_figure({})


@pytest.mark.parametrize("kwargs, exc, message", [
    ({"rate": 0.0}, ParameterError, r"rt_check.rate must be in \(0, 100000\], got 0"),
    ({"duration": 0.001}, ParameterError,
     r"rt_check.duration must give at least 2 samples at rate = 1000 Hz, got 0.001 s"),
    ({"n": 3}, ParameterError, r"rt_check.plant: no built-in plant has n = 3 joints"),
    ({"plant": 3}, ParameterTypeError, r"rt_check.plant must be a Plant, 'two-link' or a "
                                       r"robot name, got int"),
    ({"controller": "pd-gravity"}, ParameterError, r"rt_check.controller must be one of"),
    ({"controller": tc.TDC(2)}, ParameterError,
     r"rt_check.controller has dt = 0.001 s; rate asks for 0.002 s"),
    ({"duration": 1e9}, ParameterError,
     r"rt_check.duration must give at most 1000000 samples at rate = 1000 Hz \(duration <= "
     r"1000 s\), got 1e\+09 s"),
    ({"plant": "two-link", "n": 7}, ParameterError,
     r"rt_check.n = 7 does not match the plant two-link, which has 2 joints"),
    ({"controller": tc.TDC(3, dt=0.002, L=0.002), "n": 2}, ParameterError,
     r"rt_check.n = 2 does not match the controller's 3 joints"),
    ({"n": 10**9}, ParameterError, r"rt_check.n must be an integer in \[1, 1000\], got 1000000000"),
    ({"substeps": 10**9}, ParameterError, r"rt_check.substeps must be an integer in \[1, 10000\]"),
])
def test_bad_arguments_are_named(kwargs, exc, message):
    args = {"rate": 500.0, "duration": 0.01} if "rate" not in kwargs else {"duration": 0.01}
    if "duration" in kwargs:
        args = {"rate": 1000.0}
    with pytest.raises(exc, match=message):
        rt_check(**{**args, **kwargs})


def test_delay_figure_draws_a_curve_per_controller_and_marks_diverged_runs():
    fig = plotting.delay_figure([0, 1, 2], {"antsm": [1e-3, 2e-3, np.nan],
                                            "tdc": [2e-3, 3e-3, 4e-3]})
    ax = fig.get_axes()[0]
    assert ax.get_title(loc="left") == "RMSE against delay (x: diverged)"
    assert ax.get_yscale() == "log" and ax.get_xlabel() == "delay [samples]"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(labels) == 2 and labels[0].startswith("ANTSM")
    crosses = [line for line in ax.get_lines() if line.get_marker() == "x"]
    assert len(crosses) == 1 and list(crosses[0].get_xdata()) == [2.0]
    quiet = plotting.delay_figure([0, 1], {"tdc": [1e-3, 2e-3]}, title="case 1")
    assert quiet.get_axes()[0].get_title(loc="left") == "case 1"
    with pytest.raises(tc.ShapeError):
        plotting.delay_figure([0, 1], {"tdc": [1e-3]})


@pytest.mark.parametrize("missed, status, met, verdict", [
    (0, "ok", True, "completed, no deadline missed"),
    (28, "ok", False, "completed, 28 deadlines missed"),
    (0, "stopped at sample 3: the plant state became non-finite", False,
     "stopped at sample 3: the plant state became non-finite"),
])
def test_the_verdict_counts_the_missed_deadlines_in_the_document(missed, status, met,
                                                                 verdict):
    empty = np.zeros(0)
    r = RtCheckResult("tdc", "two-link", 2, 1000.0, 5000, empty, empty, empty, empty, missed,
                      status=status)
    assert r.met is met
    doc = json.loads(r.to_json())
    assert doc["verdict"] == verdict and doc["met"] is met and doc["missed"] == missed
    assert r.text().splitlines()[0].endswith(f"({verdict})")


# -- task space -------------------------------------------------------------------------------

def test_the_task_space_antsm_runs_its_compiled_step_and_reports_the_task_error():
    """Two-link arm, task-space ANTSM by name: the compiled sample ran, along the tip path of
    the joint-space check's reference, and the task error [m] is finite and small."""
    r = rt_check("antsm", space="task", rate=1000.0, duration=0.05)
    assert (r.controller, r.plant, r.space, r.samples) == ("task-antsm", "two-link", "task", 50)
    assert r.status == "ok" and r.compiled_step is True
    assert r.task_error_m.shape == (50,) and np.all(np.isfinite(r.task_error_m))
    # The path starts where the arm is (q = 0): the error starts at zero and stays small.
    assert r.task_error_m[0] < 1e-9 and r.task_error()["max"] < 0.05
    doc = json.loads(r.to_json())
    assert doc["space"] == "task" and doc["compiled_step"] is True
    assert set(doc["task_error_m"]) == {"rms", "max", "final"}
    assert "task error [m]: rms" in r.text() and "compiled step: yes" in r.text()
    joint = json.loads(rt_check("antsm", rate=1000.0, duration=0.01).to_json())
    assert joint["space"] == "joint" and "task_error_m" not in joint


def test_a_task_space_object_runs_in_task_space_and_says_when_it_stepped_in_python():
    """A task-space controller object is run as given (task space inferred); the Python path
    (damping = 0: the SVD pseudo-inverse) is reported as such."""
    from tdcontrol.controllers.registry import build_task_space

    kin = tc.TwoLinkArm().kinematics()
    ctrl = build_task_space("tdc", kin, dt=0.002, L=0.002, damping=0.0)
    r = rt_check(ctrl, rate=500.0, duration=0.01)
    assert (r.controller, r.space, r.samples, r.compiled_step) == ("task-tdc", "task", 5, False)
    assert np.all(np.isfinite(r.task_error_m)) and np.all(np.isfinite(ctrl.x))


@pytest.mark.parametrize("kwargs, message", [
    ({"space": "cartesian"}, r"rt_check.space must be one of 'joint', 'task'"),
    ({"controller": "pid", "space": "task"}, r"rt_check.controller must be one of 'antsm', "
                                             r"'cntsm', 'ntsm', 'tdc', got 'pid'"),
    ({"controller": tc.TDC(2, dt=0.002, L=0.002), "space": "task"},
     r"rt_check.space must be 'joint' \(or None\) for the joint-space controller 'tdc'"),
])
def test_bad_task_space_arguments_are_named(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        rt_check(**{"rate": 500.0, "duration": 0.01, **kwargs})


@pytest.mark.robots
def test_the_panda_task_space_antsm_steps_compiled_on_its_circle():
    pytest.importorskip("mujoco")
    r = rt_check("antsm", space="task", plant="panda", rate=1000.0, duration=0.02)
    assert (r.controller, r.plant, r.n, r.samples) == ("task-antsm", "panda", 7, 20)
    assert r.compiled_step is True and r.task_error()["max"] < 5e-3
