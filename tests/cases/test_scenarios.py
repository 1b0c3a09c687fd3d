"""Robot scenarios: every controller on the Panda and the UR5 (shortened), the payload, the gain
rule, the errors and the metrics document."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tdcontrol import ANTSM, CNTSM, NTSM, metrics, robots
from tdcontrol._memo import RecentResults
from tdcontrol.cases import scenarios
from tdcontrol.cases.paper import PAPER_GAINS
from tdcontrol.errors import ParameterError
from tdcontrol.simulation import Result
from tdcontrol.studies import documents, report

pytestmark = pytest.mark.robots

# Shortened runs: the payload comes at 0.4 s, after the TDE start-up has settled, and the run
# goes on for 0.2 s with it.
SHORT = {"duration": 0.6, "payload_time": 0.4}


@pytest.fixture(scope="module")
def engine():
    pytest.importorskip("mujoco")
    try:
        robots.load("ur5")
    except ImportError as exc:  # MissingDependency: example-robot-data is absent
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def studies(engine):
    return {name: scenarios.scenario_study(name, **SHORT) for name in scenarios.SCENARIOS}


@pytest.fixture(scope="module")
def ct_pair(engine):
    """Computed torque on the Panda scenario without the disturbance (which it cannot know
    either), without and with the payload."""
    return {m: scenarios.run_scenario("panda-payload", "computed-torque", payload_mass=m,
                                      disturbance_amplitude=0.0, **SHORT)
            for m in (0.0, 2.0)}


# ------------------------------------------------------------------------------------------
# every controller, both robots


@pytest.mark.parametrize("name", scenarios.SCENARIOS)
def test_every_controller_stays_finite_and_inside_the_torque_limits(studies, name):
    results = studies[name]
    assert list(results) == list(scenarios.CONTROLLERS)
    for controller, res in results.items():
        limit = np.asarray(res.info.scenario["torque_limit"])
        assert res.status == "ok", (controller, res.message)
        assert res.t[-1] == pytest.approx(SHORT["duration"])
        for field in ("q", "dq", "tau", "error"):
            assert np.all(np.isfinite(getattr(res, field))), (controller, field)
        assert np.all(np.abs(res.tau) <= limit + 1e-9), controller
        # The controller is told the limit, so the TDE sees the applied torque.
        assert res.settings["controller"]["tau_max"] == pytest.approx(limit.tolist())
        # Tracking, not just boundedness: after the start-up the TDC family keeps every joint
        # within a degree (payload included); computed torque, which knows neither the
        # disturbance nor the payload, within a few.
        late = res.t >= 0.2
        bound = 5.0 if controller == "computed-torque" else 1.0
        assert np.degrees(np.abs(res.error[late])).max() < bound, controller
        assert metrics.saturation_fraction(res).max() < 0.01, controller


def test_the_reference_stays_well_inside_the_joint_limits(engine):
    for name in scenarios.SCENARIOS:
        spec = scenarios.info(name)
        plant = robots.load(spec.robot)
        ref = scenarios.trajectory(name).sample(np.linspace(0.0, spec.duration, 401))[0]
        lim = plant.joint_limits
        assert np.all(ref >= lim[:, 0] + 0.3) and np.all(ref <= lim[:, 1] - 0.3), name
        # Reference at rest at every via point (the payload is picked up at rest).
        dq = scenarios.trajectory(name).sample(np.array(spec.times))[1]
        assert np.allclose(dq, 0.0)
    # Away from the elbow singularities: Panda q4, UR5 q3 far from 0 (and pi for the UR5).
    panda = np.array(scenarios.info("panda-payload").points)
    assert np.all(panda[:, 3] <= -1.4)
    ur5 = np.array(scenarios.info("ur5-tracking").points)
    assert np.all(np.abs(np.sin(ur5[:, 2])) > 0.5) and np.all(np.abs(np.sin(ur5[:, 4])) > 0.5)


def test_M_bar_meets_the_tde_condition_with_and_without_payload(studies):
    for name, results in studies.items():
        tde = results["antsm"].info.tde
        assert tde["source"] == "suggest_M_bar"
        assert 0.0 < tde["condition"] < 1.0, name
        if scenarios.info(name).payload_mass > 0:
            assert 0.0 < tde["condition_with_payload"] < 1.0
        else:
            assert tde["condition_with_payload"] is None
        # Shared by the TDC family, absent for the model-based baseline.
        for c in ("cntsm", "ntsm", "tdc"):
            assert results[c].info.tde == tde
            assert np.allclose(results[c].settings["controller"]["M_bar"], tde["M_bar"])
        assert results["computed-torque"].info.tde is None


def test_the_tde_of_a_scenario_is_found_once_for_runs_that_differ_in_draws_only(engine,
                                                                                 monkeypatch):
    # A Monte Carlo sweep's runs differ in seeds and draws: M_bar and its condition are found
    # once; a setting the plant, the nominal model or the bounds are made of finds them again.
    monkeypatch.setattr(scenarios, "_TDE", RecentResults(64))
    found = []
    find = scenarios._find_tde
    monkeypatch.setattr(scenarios, "_find_tde", lambda *a: found.append(a[3]) or find(*a))
    short = {"duration": 0.02}
    first = scenarios.run_scenario("ur5-tracking", "tdc", seed=1, **short).info.tde
    again = scenarios.run_scenario("ur5-tracking", "antsm", seed=2, noise_sigma=1e-4,
                                   disturbance_phase=0.3, eta=20.0, **short).info.tde
    assert len(found) == 1 and again == first
    again["M_bar"][0] = -1.0  # the run's own copy
    assert scenarios.scenario_M_bar("ur5-tracking", duration=0.02) == first
    others = [scenarios.scenario_M_bar("ur5-tracking", **change)
              for change in ({"mass_scale": 1.1}, {"bounds_margin": 0.3}, {"Fv": 0.5},
                             {"payload_mass": 1.0}, {"M_bar": first["M_bar"]})]
    assert len(found) == 6
    assert others[0]["M_bar"] != first["M_bar"] and others[1]["bounds"] != first["bounds"]
    assert others[3]["condition_with_payload"] is not None
    assert others[4]["source"] == "override" and others[4]["M_bar"] == first["M_bar"]
    # What is found with the memory is what is found without it.
    monkeypatch.setattr(scenarios, "_TDE", RecentResults(0))
    assert scenarios.scenario_M_bar("ur5-tracking") == first and len(scenarios._TDE) == 0


def test_M_bar_is_chosen_in_the_box_of_the_via_points(engine):
    bounds = scenarios.scenario_bounds("panda-payload", margin=0.1)
    points = np.array(scenarios.info("panda-payload").points)
    assert np.allclose(bounds[:, 0], points.min(axis=0) - 0.1)
    assert np.allclose(bounds[:, 1], points.max(axis=0) + 0.1)
    # Clipped to the joint limits: Panda joint 4 may not exceed -0.0698 rad.
    wide = scenarios.scenario_bounds("panda-payload", margin=2.0)
    assert wide[3, 1] == pytest.approx(-0.0698)


# ------------------------------------------------------------------------------------------
# the payload


def test_payload_makes_the_tde_error_jump(studies):
    res = studies["panda-payload"]["tdc"]
    k = int(np.argmax(res.t >= SHORT["payload_time"]))  # the plant's own switching rule
    tde_err = res.h - res.h_hat
    step = np.abs(np.diff(tde_err, axis=0)).max(axis=1)  # step[i]: from sample i to i + 1
    # The plant's h switches at t_p while h_hat still holds the unloaded arm's: the TDE error
    # jumps by far more than it changes from one sample to the next in the settled loop.
    assert step[k - 1] > 50.0 * step[k - 100:k - 1].max()
    # And h_hat then catches up: the TDE error decays instead of staying at the jump.
    assert np.abs(tde_err[-50:]).max() < 0.5 * np.abs(tde_err[k:k + 5]).max()


def test_payload_spoils_the_nominal_model_but_not_the_tdc_family(studies, ct_pair):
    after = (SHORT["payload_time"], SHORT["duration"])
    free, loaded = ct_pair[0.0], ct_pair[2.0]
    # The same run up to t_p: identical before the payload.
    early = free.t < SHORT["payload_time"]
    assert np.array_equal(free.tau[early], loaded.tau[early])

    def overall(res):
        return float(np.sqrt(np.mean(metrics.rmse(res, after) ** 2)))

    # The payload's weight is not in the nominal model: an error appears that the exact model
    # did not have.
    assert overall(loaded) > 10.0 * overall(free)
    # The TDE picks the payload up within samples: ANTSM, disturbance and all, stays far below.
    assert overall(studies["panda-payload"]["antsm"]) < 0.2 * overall(loaded)


# ------------------------------------------------------------------------------------------
# the gain rule


def test_unit_scales_give_the_paper_gains():
    gains = scenarios.scenario_gains("panda-payload", "antsm", error_scale=1.0, time_scale=1.0)
    for key in ("k", "a", "rho1", "rho2", "beta", "eta", "Delta", "K_min", "K_max", "phi"):
        assert gains[key] == pytest.approx(PAPER_GAINS[key]), key
    tdc = scenarios.scenario_gains("ur5-tracking", "tdc", time_scale=1.0)
    assert tdc == {"kp": pytest.approx(100.0), "kd": pytest.approx(20.0)}
    # Overrides win over the rule; unrelated gains are not handed out.
    gains = scenarios.scenario_gains("ur5-tracking", "ntsm", rho2=3.0)
    assert gains["rho2"] == 3.0 and "rho1" not in gains and "eta" not in gains


def _first_command(cls, gains, e, de):
    """The first torque of a controller with M_bar = I, from rest: its outer-loop term."""
    n = e.size
    ctrl = cls(n, M_bar=1.0, **gains)
    q = np.zeros(n)
    ctrl.reset(q)
    ref = np.stack([e, de, np.zeros(n)])
    return ctrl.step(0.0, q, np.zeros(n), ref).copy()


@pytest.mark.parametrize("cls,name", [(NTSM, "ntsm"), (CNTSM, "cntsm"), (ANTSM, "antsm")])
@pytest.mark.parametrize("eps,ts", [(0.1, 1.0), (1.0, 0.5), (3.0, 0.25)])
def test_the_rule_makes_the_law_homogeneous(cls, name, eps, ts):
    # With e -> eps e and t -> ts t the commanded acceleration must scale by eps / ts^2, so
    # that the closed loop is the paper's in the scaled variables.
    paper = scenarios.scenario_gains("panda-payload", name, error_scale=1.0, time_scale=1.0)
    scaled = scenarios.scenario_gains("panda-payload", name, error_scale=eps, time_scale=ts)
    e = np.array([0.03, -0.002, 0.0, 0.2, -0.06])
    de = np.array([-0.1, 0.05, 0.3, 0.0, -0.004])
    u = _first_command(cls, paper, e, de)
    u_scaled = _first_command(cls, scaled, eps * e, eps / ts * de)
    assert np.allclose(u_scaled, eps / ts**2 * u, rtol=1e-12, atol=0.0)


# ------------------------------------------------------------------------------------------
# names, overrides, errors


def test_scenario_names():
    assert robots.scenarios() == ["panda-payload", "ur5-tracking", "iiwa-tracking",
                                  "panda-circle"]
    assert scenarios.scenario_name("panda", "payload") == "panda-payload"
    assert scenarios.scenario_name("ur5", "tracking") == "ur5-tracking"
    assert scenarios.scenario_name("panda", "circle") == "panda-circle"
    with pytest.raises(ParameterError) as exc:
        scenarios.scenario_name("panda", "tracking")
    assert str(exc.value) == ("scenario_name('panda').kind must be one of 'payload', 'circle', "
                              "got 'tracking'")
    assert scenarios.scenario_name("iiwa", "tracking") == "iiwa-tracking"
    with pytest.raises(ParameterError) as exc:
        scenarios.scenario_name("iiwa", "payload")
    assert str(exc.value) == ("scenario_name('iiwa').kind must be one of 'tracking', got "
                              "'payload'")
    with pytest.raises(ParameterError) as exc:
        scenarios.scenario_name("two-link", "tracking")
    assert str(exc.value) == ("scenario_name.robot must be one of 'panda', 'ur5', 'iiwa', "
                              "got 'two-link'")


def test_unknown_scenario_lists_the_valid_ones():
    with pytest.raises(ParameterError) as exc:
        scenarios.run_scenario("panda-pay", "antsm")
    assert str(exc.value) == ("scenarios.name must be one of 'panda-payload', 'ur5-tracking', "
                              "'iiwa-tracking', 'panda-circle', got 'panda-pay' (did you mean "
                              "'panda-payload'?)")
    with pytest.raises(ParameterError, match="^scenarios.name must be one of"):
        robots.run("kuka-welding")


def test_unknown_controller_lists_the_valid_ones():
    with pytest.raises(ParameterError) as exc:
        scenarios.run_scenario("ur5-tracking", "pdi")
    assert str(exc.value) == ("run_scenario.controller must be one of 'antsm', 'cntsm', 'ntsm', "
                              "'tdc', 'computed-torque', 'pid', 'pd-gravity', 'pd-ndob', "
                              "'tde-sta', got 'pdi' (did you mean 'pid'?)")


def test_unknown_override_lists_the_valid_ones():
    with pytest.raises(ParameterError) as exc:
        scenarios.run_scenario("panda-payload", "tdc", kpp=1.0)
    valid = ", ".join(sorted(scenarios.OVERRIDES))
    assert str(exc.value) == (f"run_scenario: unknown override 'kpp'; valid: {valid} "
                              "(did you mean 'kp'?)")
    assert {"duration", "seed", "noise_sigma", "noise_variant", "payload_mass",
            "payload_time", "mass_scale", "friction_scale", "k", "rho1", "K_max", "kp",
            "M_bar"} <= set(scenarios.OVERRIDES)


def test_a_gain_of_another_controller_is_rejected():
    with pytest.raises(ParameterError) as exc:
        scenarios.run_scenario("panda-payload", "tdc", k=2.0)
    assert str(exc.value) == ("run_scenario: override 'k' does not apply to 'tdc'; its "
                              "gains: L, M_bar, accel_cutoff, continuous_joints, kd, kp, tau_max")
    with pytest.raises(ParameterError) as exc:
        scenarios.scenario_study("ur5-tracking", ["tdc", "computed-torque"], eta=5.0)
    assert str(exc.value) == ("scenario_study: override 'eta' does not apply to 'tdc', "
                              "'computed-torque'; their gains: L, M_bar, accel_cutoff, "
                              "continuous_joints, include_friction, kd, kp, tau_max")


def test_out_of_range_settings(engine):
    with pytest.raises(ParameterError) as exc:
        scenarios.run_scenario("panda-payload", "antsm", duration=12.0)
    assert str(exc.value) == "run_scenario.duration must be in (0, 10], got 12"
    with pytest.raises(ParameterError) as exc:
        scenarios.run_scenario("ur5-tracking", "tdc", noise_variant="C")
    assert str(exc.value) == "run_scenario.noise_variant must be one of 'A', 'B', got 'C'"
    with pytest.raises(ParameterError) as exc:
        scenarios.scenario_settings("panda-payload", payload_mass=-1.0)
    assert str(exc.value) == "scenario_settings.payload_mass must be >= 0, got -1"
    with pytest.raises(ParameterError) as exc:
        scenarios.scenario_study("ur5-tracking", [])
    assert str(exc.value) == (
        "scenario_study.controllers must name at least one controller, got none")


def test_settings(engine):
    s = scenarios.scenario_settings("ur5-tracking", seed=3, Fc=0.5)
    assert s["seed"] == 3 and s["Fc"] == [0.5] * 6
    assert s["noise_sigma"] == 1e-4 and s["noise_variant"] == "A"
    # 1 % of the torque limits (150 N m, 28 N m).
    assert s["disturbance_amplitude"] == pytest.approx([1.5, 1.5, 1.5, 0.28, 0.28, 0.28])
    assert s["Fv"] == pytest.approx([1.5, 1.5, 1.5, 0.28, 0.28, 0.28])
    assert s["duration"] == 10.0 and s["dt"] == 1e-3 and s["substeps"] == 10


def test_windows():
    assert scenarios.scenario_windows("panda-payload") == {"before payload": (1.0, 5.0),
                                                          "after payload": (5.0, 10.0)}
    assert scenarios.scenario_windows("panda-payload", **SHORT) == {
        "before payload": (0.2, 0.4), "after payload": (0.4, 0.6)}
    # The payload never comes, or there is none: no payload windows.
    assert scenarios.scenario_windows("panda-payload", duration=4.0) == {}
    assert scenarios.scenario_windows("panda-payload", payload_mass=0.0) == {}
    assert scenarios.scenario_windows("ur5-tracking") == {}


# ------------------------------------------------------------------------------------------
# overrides reach the run


def test_overrides_reach_the_plant_the_model_and_the_noise(engine):
    base = {"duration": 0.05, "M_bar": 0.2}
    a = robots.run("ur5-tracking", controller="tdc", seed=1, **base)
    b = robots.run("ur5-tracking", controller="tdc", seed=1, **base)
    c = robots.run("ur5-tracking", controller="tdc", seed=2, **base)
    assert isinstance(a, Result) and a.info.scenario["name"] == "ur5-tracking"
    assert a.info.tde["source"] == "override"
    assert np.array_equal(a.tau, b.tau)  # deterministic for a seed
    assert not np.array_equal(a.tau, c.tau)  # the noise enters
    assert a.settings["noise"] == {"sigma": 1e-4, "variant": "A"}
    quiet = robots.run("ur5-tracking", controller="tdc", noise_sigma=0.0, **base)
    assert quiet.settings["noise"] is None
    # A mass error of the nominal model changes the computed torque from the first sample on.
    exact = scenarios.run_scenario("ur5-tracking", "computed-torque", duration=0.01)
    light = scenarios.run_scenario("ur5-tracking", "computed-torque", duration=0.01,
                                   mass_scale=0.9)
    assert light.info.scenario["mass_scale"] == 0.9
    # At rest on the reference M and G scale with the masses, and friction at zero velocity is
    # zero: the first torque scales exactly.
    assert np.abs(exact.tau[0]).max() > 1.0
    assert np.allclose(light.tau[0], 0.9 * exact.tau[0], rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------------------------------
# metrics.json


def test_scenario_metrics_schema(studies, tmp_path):
    results = studies["panda-payload"]
    doc = documents.scenario_document(results, "panda-payload")
    assert {"scenario", "label", "case", "settings", "controllers",
            "tdcontrol_version"} <= set(doc)
    assert doc["scenario"] == doc["label"] == "panda-payload" and doc["case"] is None
    windows = scenarios.scenario_windows("panda-payload", **SHORT)
    assert doc["settings"]["windows"] == {k: list(w) for k, w in windows.items()}
    assert doc["settings"]["tde"] == results["antsm"].info.tde
    assert doc["settings"]["duration"] == SHORT["duration"]
    assert set(doc["settings"]["controllers"]) == set(scenarios.CONTROLLERS)
    assert list(doc["controllers"]) == list(scenarios.CONTROLLERS)
    for c, rec in doc["controllers"].items():
        expected = json.loads(json.dumps(metrics.summary(results[c], windows=windows)))
        assert {k: rec[k] for k in expected} == expected
        assert set(rec["windows"]) == {"before payload", "after payload"}
        assert rec["status"] == "ok" and rec["message"] == "" and rec["role"]
        assert rec["saturation_fraction"] == metrics.saturation_fraction(results[c]).tolist()
        assert len(rec["rmse"]) == 7
    json.dumps(doc, allow_nan=False)  # strict JSON: NaN written as null
    # A run written and read back carries its scenario.
    path = results["antsm"].save(tmp_path / "antsm.npz")
    again = documents.scenario_document({"antsm": Result.load(path)}, "panda-payload")
    assert again["controllers"]["antsm"] == doc["controllers"]["antsm"]

    md = report.blocks_to_markdown(report._rmse_table_blocks(doc))
    after = doc["controllers"]["antsm"]["windows"]["after payload"]
    assert f"{math.degrees(after[0]):.4f}" in md
    assert "after payload" in md and "before payload" in md


def test_scenario_metrics_without_payload_and_errors(studies):
    doc = documents.scenario_document(studies["ur5-tracking"], "ur5-tracking")
    assert doc["settings"]["windows"] == {}
    assert all(rec["windows"] == {} for rec in doc["controllers"].values())
    with pytest.raises(ParameterError) as exc:
        documents.scenario_document(studies["ur5-tracking"], "panda-payload")
    assert str(exc.value) == ("scenario_document.results['antsm'] is a run of scenario "
                              "'ur5-tracking', not 'panda-payload'")
    with pytest.raises(ParameterError, match="^scenario_document.results must be a non-empty"):
        documents.scenario_document({}, "ur5-tracking")


def test_saturation_fraction_counts_samples_at_the_limit(studies):
    res = studies["ur5-tracking"]["tdc"]
    limit = np.asarray(res.info.scenario["torque_limit"])
    # With a limit just above the largest torque of joint 1, exactly that sample saturates.
    lim = limit.copy()
    lim[0] = np.abs(res.tau[:, 0]).max()
    frac = metrics.saturation_fraction(res, lim)
    assert frac[0] == pytest.approx(np.sum(np.abs(res.tau[:, 0]) >= lim[0]) / res.t.size)
    assert frac[0] > 0.0 and np.all(frac[1:] == 0.0)
