"""The one name -> controller registry, the metric table and the run metadata of a Result."""

import dataclasses
import inspect
import json

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import controllers, metrics
from tdcontrol.cases import paper
from tdcontrol.errors import ParameterError
from tdcontrol.simulation import _loop


def test_names_and_parameters_are_read_off_the_classes():
    assert controllers.NAMES == ("antsm", "cntsm", "ntsm", "tdc", "computed-torque")
    for name, cls in controllers.CONTROLLERS.items():
        assert cls.name == name
        # the velocity estimator's keywords are options outside the parameters (estimators.md)
        signature = [p for p in inspect.signature(cls).parameters
                     if p not in ("n", "model", "dt", "on_bad_measurement", "velocity",
                                  "velocity_options", "filtered_tde")]
        assert controllers.parameters(name) == tuple(signature)
        assert set(controllers.law_gains(name)) <= set(signature)
    assert controllers.parameters("tdc") == ("kp", "kd", "M_bar", "L", "accel_cutoff",
                                             "tau_max", "continuous_joints")


def test_build_is_the_class_with_those_parameters():
    a = controllers.build("antsm", 7, eta=30.0, dt=2e-3, L=2e-3)
    b = tc.ANTSM(7, eta=30.0, dt=2e-3, L=2e-3)
    assert type(a) is tc.ANTSM and a.params() == b.params() and a.dt == b.dt == 2e-3
    for name in ("cntsm", "ntsm", "tdc"):
        assert controllers.build(name, 3).params() == controllers.controller_class(name)(3).params()


def test_build_rejects_unknown_names_and_parameters():
    with pytest.raises(ParameterError) as exc:
        controllers.build("antsn", 2)
    assert str(exc.value) == ("controllers.name must be one of 'antsm', 'cntsm', 'ntsm', 'tdc', "
                              "'computed-torque', 'pid', 'pd-gravity', 'pd-ndob', 'tde-sta', "
                              "got 'antsn' (did you mean 'antsm'?)")
    with pytest.raises(ParameterError, match=r"^controllers.build\('cntsm'\): unknown parameter "
                                             r"'eta'; valid: .*"):
        controllers.build("cntsm", 2, eta=30.0)
    with pytest.raises(ParameterError, match="must be given: 'computed-torque' is handed a "
                                             "model explicitly"):
        controllers.build("computed-torque", 2)
    with pytest.raises(ParameterError, match=r"\.n must equal the model's n = 2, got 3"):
        controllers.build("computed-torque", 3, model=paper.arm())
    assert controllers.build("computed-torque", model=paper.arm()).n == 2


def test_tunable_gains_are_the_numeric_gains_and_M_bar():
    assert controllers.tunable_gains("tdc") == ("kp", "kd", "M_bar")
    assert "switching" not in controllers.tunable_gains("antsm")
    assert controllers.tunable_gains("antsm")[-1] == "M_bar"
    with pytest.raises(ParameterError, match="must name a model-free controller"):
        controllers.tunable_gains("computed-torque")


def test_the_paper_and_the_run_files_use_the_registry():
    assert paper.CONTROLLERS == controllers.NAMES
    assert paper.CONTROLLER_PARAMETERS == {n: controllers.parameters(n)
                                           for n in controllers.NAMES}
    ctrl = paper.controller("antsm", eta=30.0)
    assert ctrl.params() == controllers.build("antsm", 2,
                                              **{**paper.PAPER_GAINS, "eta": 30.0}).params()


# -- names, roles, spaces and tags -------------------------------------------------------------

def test_every_list_of_names_is_derived_from_the_registry_in_the_old_order():
    """Output files, tables and figures list controllers in these orders: the literal tuples
    the modules kept by hand before the registry owned the names."""
    from tdcontrol.cases import scenarios, task_space
    from tdcontrol.cli._common import model_free_controllers
    from tdcontrol.studies import claims, design, reproduce

    reg = controllers.registry
    assert reg.names() == controllers.NAMES == ("antsm", "cntsm", "ntsm", "tdc",
                                                "computed-torque")
    assert reproduce.STUDY_CONTROLLERS == ("antsm", "cntsm", "ntsm", "tdc", "computed-torque")
    assert reproduce.ROBOT_CONTROLLERS == ("antsm", "cntsm", "ntsm", "tdc", "computed-torque")
    assert reproduce.FIGURE_CONTROLLERS == ("antsm", "cntsm", "ntsm", "tdc")
    assert claims.PAPER_CONTROLLERS == reproduce.PAPER_CONTROLLERS == ("antsm", "cntsm", "ntsm")
    assert task_space.CARTESIAN_CONTROLLERS == ("antsm", "cntsm", "ntsm", "tdc")
    assert task_space.PANDA_CIRCLE_CONTROLLERS == ("antsm", "cntsm", "ntsm", "tdc",
                                                   "antsm-joint", "computed-torque")
    assert scenarios.CONTROLLERS == paper.CONTROLLERS == controllers.NAMES
    assert design.CONTROLLERS == model_free_controllers() == ("antsm", "cntsm", "ntsm", "tdc")
    assert reg.names(tag="extra") == ("tdc", "computed-torque")
    assert reg.names(tag="extra", model_free=True) == ("tdc",)
    # The tables' role texts cover the registered names, in that order.
    assert tuple(paper.ROLES) == tuple(scenarios.ROLES) == controllers.NAMES
    assert tuple(reg.TASK_SPACE) == controllers.NAMES


def test_each_controller_has_a_role_spaces_and_tags():
    reg = controllers.registry
    assert reg.names(role="paper") == ("antsm", "cntsm", "ntsm")
    assert reg.names(role="extra") == ("tdc",)
    assert reg.names(role="baseline") == ("computed-torque",)
    assert reg.names(model_free=True) == ("antsm", "cntsm", "ntsm", "tdc")
    assert reg.names(model_free=False) == ("computed-torque",)
    assert reg.names(space="joint") == reg.names(space="task") == controllers.NAMES
    assert reg.names(tag="proposed") == ("antsm",)
    assert reg.names(tag="tdc-family") == reg.names(model_free=True)
    assert reg.names(role="paper", tag="adaptive") == ("antsm",)
    assert reg.names(role="baseline", model_free=True) == ()
    for name in controllers.NAMES:
        entry = reg.info(name)
        assert entry.name == name and entry.role in reg.ROLES and entry.role in entry.tags
        assert entry.model_free == (not reg.is_model_based(name))
        assert entry.joint is controllers.CONTROLLERS[name]
        assert entry.task is reg.TASK_SPACE[name] and entry.spaces == ("joint", "task")
        assert set(entry.tags) <= set(reg.TAGS) and entry.description
    with pytest.raises(dataclasses.FrozenInstanceError):
        reg.info("antsm").role = "extra"


def test_names_and_info_reject_unknown_filters():
    reg = controllers.registry
    with pytest.raises(ParameterError, match=r"^controllers.names.role must be one of "
                                             r"'paper', 'extra', 'baseline', 'user', got 'papers'"):
        reg.names(role="papers")
    with pytest.raises(ParameterError, match=r"^controllers.names.space must be one of "
                                             r"'joint', 'task', got 'cartesian'"):
        reg.names(space="cartesian")
    with pytest.raises(ParameterError, match=r"^controllers.names.tag must be one of"):
        reg.names(tag="robust")
    with pytest.raises(ParameterError, match="model_free must be True, False or None"):
        reg.names(model_free=1)
    with pytest.raises(ParameterError, match=r"^controllers.name must be one of"):
        reg.info("pdi")


def test_build_in_task_space_is_the_task_space_form():
    kin = paper.arm().kinematics()
    for name in controllers.registry.names(space="task", model_free=True):
        a = controllers.build(name, space="task", kinematics=kin, dt=2e-3)
        b = controllers.registry.build_task_space(name, kin, dt=2e-3)
        assert type(a) is controllers.registry.TASK_SPACE[name] and a.name == f"task-{name}"
        assert a.params() == b.params() and a.dt == 2e-3
    ct = controllers.build("computed-torque", 2, space="task", kinematics=kin,
                           model=paper.arm(), kp=50.0)
    assert type(ct) is tc.controllers.TaskSpaceComputedTorque and ct.kp.tolist() == [50.0, 50.0]
    assert controllers.build("tdc", 2, space="joint").params() == controllers.build(
        "tdc", 2).params()
    with pytest.raises(ParameterError, match=r"kinematics must be given in task space"):
        controllers.build("antsm", 2, space="task")
    with pytest.raises(ParameterError, match=r"\.n must equal the kinematics' n = 2, got 3"):
        controllers.build("antsm", 3, space="task", kinematics=kin)
    with pytest.raises(ParameterError, match=r"kinematics must be given only with "
                                             r"space='task'"):
        controllers.build("antsm", 2, kinematics=kin)
    with pytest.raises(ParameterError, match=r"^controllers.build.space must be one of "
                                             r"'joint', 'task', got 'cartesian'"):
        controllers.build("antsm", 2, space="cartesian")
    with pytest.raises(ParameterError, match=r"build_task_space\('tdc'\): unknown parameter "
                                             r"'eta'"):
        controllers.build("tdc", space="task", kinematics=kin, eta=3.0)


# -- the metric table --------------------------------------------------------------------------

def test_the_metric_table_is_the_summary_and_the_loop_rows():
    assert tuple(metrics.METRICS) == _loop.METRICS
    rows = {"rmse": _loop.M_RMSE, "rmse_after_1s": _loop.M_AFTER, "max_abs_error": _loop.M_MAX_E,
            "iae": _loop.M_IAE, "ise": _loop.M_ISE, "itae": _loop.M_ITAE,
            "rms_torque": _loop.M_RMS_TAU, "tau_total_variation": _loop.M_TV,
            "tde_error_rms": _loop.M_TDE, "K_hat_mean": _loop.M_K_MEAN,
            "K_hat_max": _loop.M_K_MAX}
    assert {name: _loop.METRICS[i] for name, i in rows.items()} == {n: n for n in rows}
    res = paper.run(1, "antsm", duration=0.05)
    summary = res.metrics()
    assert [k for k in summary if k != "windows"] == list(metrics.METRICS)


def test_joints_combine_by_the_rule_of_the_table():
    values = np.array([[3.0, 1.0], [4.0, 1.0]])  # joints along the first axis
    np.testing.assert_allclose(metrics.combine_joints("rmse", values),
                               [np.sqrt(12.5), 1.0])
    np.testing.assert_allclose(metrics.combine_joints("max_abs_error", values), [4.0, 1.0])
    np.testing.assert_allclose(metrics.combine_joints("K_hat_mean", values), [3.5, 1.0])
    np.testing.assert_allclose(metrics.combine_joints("iae", values), [7.0, 2.0])
    assert metrics.unit("rmse") == "rad" and metrics.unit("tau_total_variation") == "N m"
    assert metrics.unit("saturation_fraction") == "1" and metrics.unit("nonsense") == ""
    with pytest.raises(ParameterError, match=r"^combine_joints.name must be one of rmse, "):
        metrics.combine_joints("rmse_j1", values)


# -- run metadata -------------------------------------------------------------------------------

def test_run_info_is_set_when_the_result_is_built_and_saved_with_it(tmp_path):
    res = paper.run(2, "tdc", duration=0.05, noise_variant="B")
    assert res.info == tc.RunInfo(case=2, noise_variant="B")
    assert "case" not in res.settings and "noise_variant" not in res.settings
    back = tc.Result.load(res.save(tmp_path / "r.npz"))
    assert back.info == res.info and back.settings == res.settings
    plain = tc.simulate(paper.arm(), paper.controller("tdc"), paper.trajectory(1),
                        duration=0.01)
    assert plain.info == tc.RunInfo()


def test_result_files_of_0_1_keep_their_case_in_the_metadata(tmp_path):
    """0.1 wrote the case into settings; such a file loads with it in ``info``."""
    res = paper.run(1, "antsm", duration=0.02)
    path = res.save(tmp_path / "old.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    meta.pop("info")
    meta["settings"].update(case=1, noise_variant=None)
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez_compressed(tmp_path / "old.npz", **arrays)
    old = tc.Result.load(tmp_path / "old.npz")
    assert old.info == tc.RunInfo(case=1) and "case" not in old.settings


def test_the_runner_is_public_and_gives_the_numbers_of_paper_run():
    from tdcontrol.studies import run_chunk

    spec = {"case": 1, "controller": "cntsm", "seed": 0, "overrides": {"duration": 0.1}}
    (row,) = run_chunk([spec])
    ref = paper.run(1, "cntsm", duration=0.1).metrics()
    assert row["status"] == "ok"
    assert [row["rmse_j1"], row["rmse_j2"]] == ref["rmse"]


def test_one_override_builder_for_run_and_monte_carlo():
    case = paper.build_run(1, "antsm", duration=0.05, m2=1.3, eta=25.0, seed=4)
    assert case.arm_overrides == {"m2": 1.3} and case.settings["seed"] == 4
    assert case.controller.params()["eta"] == [25.0, 25.0]
    a, b = case.simulate(), paper.run(1, "antsm", duration=0.05, m2=1.3, eta=25.0, seed=4)
    np.testing.assert_array_equal(a.q, b.q)
    with pytest.raises(ParameterError, match="override 'eta' does not apply to 'cntsm'"):
        paper.build_run(1, "cntsm", eta=1.0)
