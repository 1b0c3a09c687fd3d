"""The one progress display on every long command (robot runs, tune, bench), the one list of
arms behind every ``--robot``, and shell completion sourced in bash and zsh."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from test_python_plant import PythonTwoLink

import tdcontrol as tc
from conftest import run_cli
from tdcontrol import cli
from tdcontrol._progress import ProgressBar
from tdcontrol.cases import scenarios
from tdcontrol.cli.main import _build_parser
from tdcontrol.errors import ParameterTypeError
from tdcontrol.plants import robots

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow


class FakeTerminal(io.StringIO):
    """A standard error that says it is a terminal, so that the bar draws."""

    def isatty(self):
        return True


def _cli_on_terminal(argv, monkeypatch):
    """``tdcontrol argv`` with standard error a terminal: ``(status, stdout, stderr)``."""
    err, out = FakeTerminal(), io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    monkeypatch.setattr(sys, "stdout", out)
    status = cli.main(argv)
    monkeypatch.undo()
    return status, out.getvalue(), err.getvalue()


# ------------------------------------------------------------------------------------------
# simulate's progress hook


def test_simulate_reports_progress_per_chunk_on_the_stepping_path_and_changes_nothing():
    traj, ctrl = tc.paper.trajectory(1), tc.paper.controller("antsm")
    calls = []
    with_bar = tc.simulate(PythonTwoLink(**tc.paper.ARM_PARAMS), ctrl, traj, duration=0.35,
                           progress=lambda done, total: calls.append((done, total)))
    plain = tc.simulate(PythonTwoLink(**tc.paper.ARM_PARAMS), ctrl, traj, duration=0.35)
    n = plain.t.size  # 351 samples
    assert calls == [(0, n), (100, n), (200, n), (300, n), (n, n)]
    for name in ("q", "dq", "tau", "h_hat", "s"):
        np.testing.assert_array_equal(getattr(with_bar, name), getattr(plain, name))


def test_simulate_reports_before_and_after_the_compiled_loop():
    calls = []
    res = tc.simulate(tc.paper.arm(), tc.paper.controller("antsm"), tc.paper.trajectory(1),
                      duration=0.35, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(0, res.t.size), (res.t.size, res.t.size)]


def test_simulate_progress_must_be_callable():
    with pytest.raises(ParameterTypeError) as exc:
        tc.simulate(tc.paper.arm(), tc.paper.controller("antsm"), tc.paper.trajectory(1),
                    duration=0.1, progress=3)
    assert str(exc.value) == "simulate.progress must be a callable or None, got int"


# ------------------------------------------------------------------------------------------
# the bar itself


def test_a_note_never_shares_a_line_with_the_open_bar():
    term = FakeTerminal()
    bar = ProgressBar(term, unit="trials")
    bar("tune", 1, 4, "trial 0")
    drawn = term.getvalue()
    assert drawn.startswith("\rtuning") and "trials/s" in drawn and "left" in drawn
    bar.note("trial 0: J = 1", stream=term)
    after = term.getvalue()[len(drawn):]
    blank, text, redrawn = after.split("\r")[1], after.split("\r")[2], after.split("\r")[3]
    assert blank.strip() == "" and text == "trial 0: J = 1\n" and redrawn == drawn[1:]
    bar.close()
    assert term.getvalue().endswith("\n")


def test_a_note_without_a_terminal_is_the_line_alone():
    log, out = io.StringIO(), io.StringIO()  # not terminals: the bar stays silent
    bar = ProgressBar(log)
    bar("tune", 1, 4)
    bar.note("trial 0", stream=out)
    assert log.getvalue() == "" and out.getvalue() == "trial 0\n"


# ------------------------------------------------------------------------------------------
# one list of arms


def _choices_of(*options):
    """``{(command, option): choices}`` of the options named, in every subcommand."""
    _, subparsers = _build_parser()
    return {(name, option): tuple(action.choices or ())
            for name, parser in subparsers.items() for action in parser._actions
            for option in options if option in action.option_strings}


def test_every_robot_option_takes_the_one_list_of_arms():
    found = _choices_of("--robot", "--plant")
    # Every command that chooses a plant takes --robot (rt-check also its older --plant).
    assert set(found) == {("run", "--robot"), ("check-mbar", "--robot"), ("design", "--robot"),
                          ("rt-check", "--robot"), ("rt-check", "--plant"),
                          ("export-c", "--robot"), ("robustness", "--robot"),
                          ("tune", "--robot")}
    assert set(found.values()) == {robots.ARMS}
    assert robots.ARMS == ("two-link", *robots.available())
    for option in ("--robot", "--plant"):
        status, _, err = run_cli(["rt-check", option, "kuka"])
        assert status == 2 and err == ("tdcontrol: error: argument --robot/--plant: unknown "
                                       "robot 'kuka'; valid: two-link, panda, ur5, iiwa (see "
                                       "'tdcontrol rt-check --help')\n")


def test_the_commands_of_the_tdc_family_take_the_same_controllers():
    from tdcontrol.cli._common import exportable_controllers
    from tdcontrol.controllers import registry
    from tdcontrol.deploy.export_c import EXPORTABLE

    found = _choices_of("--controller", "--compare")
    family = tuple(n for n in registry.NAMES if not registry.is_model_based(n))
    for key in [("design", "--controller"), ("design", "--compare")]:
        assert found[key] == family, key
    # What the C export writes: the family and the model-free baselines, in registry order.
    exported = exportable_controllers()
    assert exported == (*family, "pid", "tde-sta")
    assert set(exported) <= set(EXPORTABLE)
    for key in [("export-c", "--controller"), ("rt-check", "--controller")]:
        assert found[key] == exported, key
    assert _choices_of("--controllers")[("reproduce", "--controllers")] == registry.NAMES


def test_every_arm_of_the_catalogue_has_a_scenario_for_run():
    with_scenario = {scenarios.info(name).robot for name in scenarios.available()}
    assert set(robots.available()) <= with_scenario
    # The robot study itself is unchanged: the iiwa scenario is only for run --robot.
    assert scenarios.SCENARIOS == ("panda-payload", "ur5-tracking")
    assert scenarios.scenario_name("iiwa", "tracking") == "iiwa-tracking"


def test_run_robot_two_link_is_the_paper_case(tmp_path):
    argv = ["--duration", "0.2", "--json"]
    status, out, err = run_cli(["run", "--robot", "two-link", "--case", "2", *argv,
                                "--out", str(tmp_path / "a")])
    assert status == 0, err
    by_robot = json.loads(out)
    status, out, _ = run_cli(["run", "--case", "2", *argv, "--out", str(tmp_path / "b")])
    by_case = json.loads(out)
    assert by_robot["label"] == by_case["label"] == "case2-antsm"
    assert by_robot["metrics"]["rmse"] == by_case["metrics"]["rmse"]
    status, out, _ = run_cli(["run", "--robot", "two-link", *argv,
                              "--out", str(tmp_path / "c")])
    assert status == 0 and json.loads(out)["label"] == "case1-antsm"  # default: case 1


@pytest.fixture(scope="module")
def mujoco_arms():
    pytest.importorskip("mujoco")
    try:
        robots.load("ur5")
    except ImportError as exc:  # MissingDependency: example-robot-data is absent
        pytest.skip(str(exc))


@pytest.mark.robots
def test_run_robot_iiwa_runs_its_scenario(mujoco_arms, tmp_path):
    status, out, err = run_cli(["run", "--robot", "iiwa", "--duration", "0.3", "--json",
                                "--out", str(tmp_path)])
    assert status == 0, err
    doc = json.loads(out)
    assert doc["scenario"] == "iiwa-tracking" and doc["status"] == "ok"
    assert len(doc["metrics"]["rmse"]) == 7 and all(x > 0 for x in doc["metrics"]["rmse"])


# ------------------------------------------------------------------------------------------
# progress of the long commands, on standard error only


@pytest.mark.robots
def test_a_robot_run_draws_its_progress_in_samples(mujoco_arms, tmp_path, monkeypatch):
    status, out, err = _cli_on_terminal(["run", "--robot", "ur5", "--duration", "0.3",
                                         "--json", "--out", str(tmp_path / "a")], monkeypatch)
    assert status == 0
    assert json.loads(out)["scenario"] == "ur5-tracking"  # stdout: the document only
    assert "simulating" in err and "samples/s" in err and "left" in err
    assert "301/301" in err and "ur5-tracking antsm" in err
    status, out, err = _cli_on_terminal(["run", "--robot", "ur5", "--duration", "0.3",
                                         "--quiet", "--out", str(tmp_path / "b")], monkeypatch)
    assert status == 0 and out == "" and err == ""


def test_tune_optuna_reports_each_trial(tmp_path):
    pytest.importorskip("optuna")
    from tdcontrol.studies import tuning

    calls = []
    with tuning.quiet_optuna():
        res = tuning.optimize(1, trials=3, mc_runs=1, duration=0.05, out=tmp_path,
                              progress=lambda *a: calls.append(a))
    assert res.n_trials == 3
    assert calls == [("tune", 1, 3, "trial 0"), ("tune", 2, 3, "trial 1"),
                     ("tune", 3, 3, "trial 2")]


def test_tune_remark1_reports_the_runs_of_each_step():
    from tdcontrol.studies import tuning

    calls = []
    res = tuning.remark1(1, duration=1.0, progress=lambda *a: calls.append(a))
    done = [c[1] for c in calls]
    assert all(c[0] == "tune" and c[2] == res.n_runs for c in calls)
    assert done == sorted(done) and len(set(done)) == len(done)  # strictly increasing
    assert done[-1] == res.n_runs and len(calls) == len(res.steps) + 1
    assert calls[0][3] == "step 1: M_bar"


def test_tune_draws_a_bar_beside_clean_trial_lines(tmp_path, monkeypatch):
    pytest.importorskip("optuna")
    argv = ["tune", "--procedure", "optuna", "--trials", "2", "--mc-runs", "1",
            "--duration", "0.05", "--out", str(tmp_path)]
    status, out, err = _cli_on_terminal(argv, monkeypatch)
    assert status == 0
    assert "tuning" in err and "trials/s" in err and "2/2" in err
    lines = out.splitlines()
    assert lines[0].startswith("trial 0: J = ") and lines[1].startswith("trial 1: J = ")
    assert "\r" not in out  # the bar never lands on standard output
    status, out, err = _cli_on_terminal([*argv, "--json"], monkeypatch)
    assert status == 0 and json.loads(out)["n_trials"] == 4  # the stored study goes on
    assert "trial 2: J = " in err  # with --json the lines go to standard error
    status, out, err = _cli_on_terminal([*argv, "--quiet"], monkeypatch)
    assert status == 0 and out == "" and err == ""


def test_bench_draws_a_bar_per_section_and_keeps_json_clean(monkeypatch):
    status, out, err = _cli_on_terminal(["bench", "--quick", "--only", "step", "--json"],
                                        monkeypatch)
    assert status == 0
    assert "step" in json.loads(out)
    assert "bench" in err and "sections/s" in err and "1/1" in err


# ------------------------------------------------------------------------------------------
# shell completion, sourced in the shells themselves


def _completion_file(tmp_path, shell):
    status, script, _ = run_cli(["completion", shell])
    assert status == 0
    path = tmp_path / f"tdcontrol.{shell}"
    path.write_text(script)
    return path


def _complete_bash(script, *words):
    """What bash's completion function offers for ``tdcontrol WORDS`` (the last one the word
    being completed)."""
    line = " ".join(f"'{w}'" for w in ("tdcontrol", *words))
    code = (f"source '{script}'; COMP_WORDS=({line}); COMP_CWORD={len(words)}; _tdcontrol; "
            'printf "%s\\n" "${COMPREPLY[@]}"')
    proc = subprocess.run(["bash", "-c", code], capture_output=True, text=True, check=True)
    return proc.stdout.split()


@pytest.mark.skipif(shutil.which("bash") is None, reason="bash is not installed")
def test_bash_completion_offers_commands_options_and_choices(tmp_path):
    script = _completion_file(tmp_path, "bash")
    proc = subprocess.run(["bash", "-c", f"source '{script}'; complete -p tdcontrol"],
                          capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "complete -F _tdcontrol tdcontrol"
    assert set(_complete_bash(script, "")) >= {c.name for c in cli.COMMANDS}
    assert _complete_bash(script, "ch") == ["check-mbar"]
    assert _complete_bash(script, "check-mbar", "--st") == ["--strict"]
    assert set(_complete_bash(script, "run", "--")) >= {"--robot", "--quiet", "--json"}
    assert _complete_bash(script, "run", "--robot", "") == list(robots.ARMS)
    assert _complete_bash(script, "tune", "--procedure", "o") == ["optuna"]


@pytest.mark.skipif(shutil.which("bash") is None or shutil.which("tdcontrol") is None,
                    reason="bash or the installed tdcontrol command is missing")
def test_the_installed_command_completes_in_bash_as_documented():
    proc = subprocess.run(["bash", "-c", 'eval "$(tdcontrol completion bash)"; '
                           "complete -p tdcontrol"], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "complete -F _tdcontrol tdcontrol"


def _complete_zsh(script, *words):
    """The candidates the zsh script (bash's function through bashcompinit) hands to zsh,
    and the completer registered for tdcontrol; zsh arrays count from 1 unless KSH_ARRAYS,
    which bashcompinit sets while it completes."""
    line = " ".join(f"'{w}'" for w in ("tdcontrol", *words))
    code = (f"autoload -U compinit && compinit -u -D; source '{script}'; setopt ksharrays; "
            f"COMP_WORDS=({line}); COMP_CWORD={len(words)}; _tdcontrol; "
            'print -l -- "${COMPREPLY[@]}"; print -- "comps=${_comps[tdcontrol]}"')
    proc = subprocess.run(["zsh", "-f", "-c", code], capture_output=True, text=True,
                          check=True)
    lines = proc.stdout.splitlines()
    return [w for w in lines[:-1] if w], lines[-1]


@pytest.mark.skipif(shutil.which("zsh") is None, reason="zsh is not installed")
def test_zsh_completion_offers_commands_options_and_choices(tmp_path):
    script = _completion_file(tmp_path, "zsh")
    offered, registered = _complete_zsh(script, "")
    # bashcompinit registered the script's function as zsh's completer of tdcontrol.
    assert registered == "comps=_bash_complete -F _tdcontrol"
    assert set(offered) >= {c.name for c in cli.COMMANDS}
    # bashcompinit's compgen returns every candidate and leaves the prefix matching to zsh's
    # compadd: the candidates are the subcommand's own options.
    check = _complete_zsh(script, "check-mbar", "--st")[0]
    assert {"--strict", "--samples", "--json"} <= set(check) and "--noise-variant" not in check
    assert _complete_zsh(script, "run", "--robot", "")[0] == list(robots.ARMS)


# ------------------------------------------------------------------------------------------
# --json and --quiet on every command that computes

_SWEEP = """[sweep]
name = "tiny"
case = 1
controller = "antsm"
[fixed]
duration = 0.2
[grid]
eta = [5.0, 20.0]
"""

#: A quick invocation of every command that computes (``{out}``: a fresh folder) and the
#: extras it needs.
QUICK = {
    "reproduce": (["--case", "1", "--noise-variant", "A", "--duration", "0.2",
                   "--controllers", "antsm", "--out", "{out}"], ()),
    "run": (["--case", "1", "--duration", "0.2", "--out", "{out}"], ()),
    "check-mbar": (["--robot", "two-link", "--samples", "20"], ()),
    "design": (["panda", "--dt", "0.01", "--duration", "0.2", "--samples", "20", "--compare",
                "tdc", "--out", "{out}"], ("mujoco",)),
    "bench": (["--quick", "--only", "step"], ()),
    "tune": (["--procedure", "optuna", "--trials", "1", "--mc-runs", "1", "--duration", "0.05",
              "--out", "{out}"], ("optuna",)),
    "sweep": (["{spec}", "--no-plots", "--out", "{out}"], ("pyarrow",)),
    "export-c": (["--controller", "antsm", "--joints", "2", "--unlimited", "--out", "{out}"], ()),
    "rt-check": (["--duration", "0.1"], ()),
    "robustness": (["--duration", "0.2", "--controllers", "tdc", "--effects", "latency",
                    "--out", "{out}"], ()),
}


def test_every_command_that_computes_has_a_quick_invocation_here():
    assert set(QUICK) == {c.name for c in cli.COMMANDS if c.computes}


@pytest.mark.parametrize("command", sorted(QUICK))
def test_json_is_one_document_and_quiet_prints_nothing(command, tmp_path):
    argv, needs = QUICK[command]
    for module in needs:
        pytest.importorskip(module)
    if command == "design":
        try:
            robots.load("panda")
        except ImportError as exc:
            pytest.skip(str(exc))
    spec = tmp_path / "tiny.toml"
    spec.write_text(_SWEEP)
    for flag in ("--json", "--quiet"):
        out_dir = tmp_path / flag.strip("-")
        words = [w.format(out=out_dir, spec=spec) for w in argv]
        status, out, err = run_cli([command, *words, flag])
        assert status == 0, err
        if flag == "--json":
            doc = json.loads(out)  # the whole of standard output is one document
            assert isinstance(doc, dict) and doc
        else:
            assert out == "", f"{command} --quiet printed {out[:200]!r}"


def test_sweep_draws_its_bar_only_on_a_terminal(tmp_path, monkeypatch):
    pytest.importorskip("pyarrow")
    spec = tmp_path / "tiny.toml"
    spec.write_text(_SWEEP)
    status, out, err = _cli_on_terminal(["sweep", str(spec), "--no-plots", "--out",
                                         str(tmp_path / "a")], monkeypatch)
    assert status == 0 and "sweep" in err and "runs/s" in err and "2/2" in err
    assert out.startswith("sweep tiny: 2 runs")
    status, out, err = run_cli(["sweep", str(spec), "--no-plots", "--out",
                                str(tmp_path / "b")])  # standard error is not a terminal
    assert status == 0 and err == "" and out.startswith("sweep tiny: 2 runs")


# ------------------------------------------------------------------------------------------
# default output folders: tdcontrol-<command>[-<what>]

DEFAULT_FOLDERS = [
    (["reproduce", "--case", "1", "--noise-variant", "A", "--duration", "0.2"],
     "tdcontrol-reproduce", "metrics.csv", ()),
    (["run", "--case", "1", "--duration", "0.2"], "tdcontrol-run", "metrics.json", ()),
    (["export-c", "--controller", "tdc", "--joints", "2", "--unlimited"], "tdcontrol-export-c-tdc",
     "tdc_tdc.h", ()),
    (["tune", "--procedure", "optuna", "--trials", "1", "--mc-runs", "1", "--duration", "0.05"],
     "tdcontrol-tune-optuna-case1", "optuna.toml", ("optuna",)),
    (["sweep", "tiny.toml", "--no-plots"], "tdcontrol-sweep-tiny", "runs", ("pyarrow",)),
    (["design", "panda", "--dt", "0.01", "--duration", "0.2", "--samples", "20", "--compare",
      "tdc"], "tdcontrol-design-panda", "design.toml", ("mujoco",)),
]


@pytest.mark.parametrize("argv, folder, written, needs", DEFAULT_FOLDERS,
                         ids=[a[0] for a, *_ in DEFAULT_FOLDERS])
def test_default_output_folders_follow_one_scheme(argv, folder, written, needs, tmp_path,
                                                  monkeypatch):
    for module in needs:
        pytest.importorskip(module)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(_SWEEP)
    status, _, err = run_cli([*argv, "--quiet"])
    assert status == 0, err
    assert (tmp_path / folder / written).exists()
    _, subparsers = _build_parser()
    out = next(a for a in subparsers[argv[0]]._actions if "--out" in a.option_strings)
    shown = folder.replace("-optuna-case1", "-<procedure>-case<case>").replace(
        "-tiny", "-<spec name>").replace("-panda", "-<model name>").replace(
        "-tdc", "-<controller>")
    assert f"default: {shown}" in out.help  # the help says where it writes


@pytest.mark.parametrize("argv", [
    ["run", "--scenario", "nope"],
    ["run"],  # neither --case nor --config
    ["check-mbar", "--robot", "two-link", "--M-bar", "fast"],
    ["export-c", "--joints", "2"],  # neither --controller nor --config
])
def test_a_usage_error_found_by_the_command_points_to_its_help(argv):
    status, out, err = run_cli(argv)
    assert status == 2 and out == ""
    assert err.startswith("tdcontrol: error: ") and err.count("\n") == 1
    assert err.endswith(f"(see 'tdcontrol {argv[0]} --help')\n")
    assert err.count("--help')") == 1  # said once, also where the message had it already


def test_no_help_shows_an_empty_or_missing_default():
    _, subparsers = _build_parser()
    for name, parser in subparsers.items():
        text = parser.format_help()
        for shown in ("(default: [])", "(default: None)", "(default: False)"):
            assert shown not in " ".join(text.split()), (name, shown)
