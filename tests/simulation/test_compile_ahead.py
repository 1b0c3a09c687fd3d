"""The first compilation of the fused loop on two cores (simulation/_compile_ahead.py): plant
kernels compiled in a forked child while this process compiles the controller's, for the very
types the loop passes them (the loop's results are the compiled kernels' own, which
``test_compiled_equals_uncompiled`` holds to the uncompiled code bit for bit)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from tdcontrol import _fork
from tdcontrol.cases import paper
from tdcontrol.simulation import _compile_ahead, _compile_notice, _loop, closed_loop

FORKS = _fork.available_cpus() >= 2 and sys.platform.startswith("linux")

# A paper run and a run of the other plant paths, their loop not run but typed afresh (numba's
# cache set aside for the loop alone, its lowering stopped: the costly part this check does
# not need) once the trees of compile_ahead were compiled (or, from a warm cache, loaded) for
# those runs' arguments: every function to which the loop's typing adds an overload (compiled
# or loaded) is a type the trees did not give it.
_TYPED_LOOPS = """
import json
from numba.core import caching, dispatcher, typed_passes
import tdcontrol as tc
from tdcontrol.cases import paper
from tdcontrol.simulation import _compile_ahead, _loop
runs, loop = {}, _loop.run_loop
def capture(*args):
    runs[label] = args
    return args[11].shape[0]
_loop.run_loop = capture
for label, run in (
        ("paper", lambda: paper.run(1, "antsm", duration=0.05)),
        ("other paths", lambda: tc.simulate(
            tc.TwoLinkArm(), tc.ANTSM(), paper.trajectory(1), duration=0.05,
            disturbance=tc.SineDisturbance() + tc.StepDisturbance(0.01, [0.1, 0.0])))):
    run()
_loop.run_loop = loop
class Typed(Exception):
    pass
typed = []
lower = typed_passes.NativeLowering.run_pass
def stop_at_the_loop(self, state):
    if state.func_id.func_qualname == "simulate_run_fx":
        typed.append(True)
        raise Typed
    return lower(self, state)
typed_passes.NativeLowering.run_pass = stop_at_the_loop
added = []
add = dispatcher.Dispatcher.add_overload
def spy(self, cres):
    added.append(self.py_func.__qualname__)
    return add(self, cres)
dispatcher.Dispatcher.add_overload = spy
loop._cache = caching.NullCache()
out = {}
for label, args in runs.items():
    named = dict(zip(_compile_ahead._LOOP_PARAMS, args))
    child, here = _compile_ahead._SPLIT[named["sine_path"] is not None]
    tops = [d.py_func.__qualname__ for name in (child, *here)
            for d in getattr(_compile_ahead, name)(named)]
    del added[:], typed[:]
    try:
        loop(*args)
    except Typed:
        pass
    out[label] = {"trees": tops, "typed": typed[:], "in_loop": sorted(set(added))}
print(json.dumps(out))
"""

#: What each path's trees compile, their callees included (the loop must compile none).
_AHEAD = {
    "paper": {"controller_step", "reset_state", "velocity_estimate", "two_link_constants",
              "_sine_scalars", "_rk4_sample_two_link_sine", "plant_terms", "plant_friction",
              "two_link_friction", "two_link_terms", "two_link_accel_folded"},
    "other paths": {"controller_step", "reset_state", "velocity_estimate", "rk4_sample_two_link",
                    "_start_accel_pair", "tde_inverse", "plant_terms", "plant_friction",
                    "_rk4_sample_generic", "plant_accel", "disturbance_at", "_fx_start",
                    "_fx_sample", "quantise", "_estimator", "_observe", "effect_terms"},
}
#: The functions each path's trees are made of (the rest of _AHEAD are their callees).
_TREES = {
    "paper": {"controller_step", "reset_state", "velocity_estimate", "two_link_constants",
              "_sine_scalars", "_rk4_sample_two_link_sine", "two_link_accel_folded",
              "plant_terms", "plant_friction"},
    "other paths": {"controller_step", "reset_state", "velocity_estimate", "rk4_sample_two_link",
                    "_start_accel_pair", "tde_inverse", "plant_terms", "plant_friction",
                    "_rk4_sample_generic", "plant_accel", "disturbance_at", "_fx_start",
                    "_fx_sample", "quantise"},
}


@pytest.mark.slow
def test_the_trees_are_compiled_for_the_types_the_loop_passes_them():
    # In a process of its own, on the suite's cache: the loop's typing finds every function of
    # the trees already there for its types (tried with a wrong type put into a tree: a float
    # sample index for disturbance_at, an int for velocity_estimate's flag; the loop then adds
    # that function's overload and this fails naming it).
    out = subprocess.run([sys.executable, "-c", _TYPED_LOOPS], capture_output=True, text=True,
                         check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(got) == set(_TREES)
    for label, seen in got.items():
        assert set(seen["trees"]) == _TREES[label], label
        assert seen["typed"] == [True], label  # the loop was typed to the end
        assert not _AHEAD[label] & set(seen["in_loop"]), (label, seen["in_loop"])


def _paper_args(monkeypatch):
    """The loop's argument tuple of a short paper run (the loop itself not run)."""
    seen = []
    monkeypatch.setattr(_loop, "run_loop", lambda *a: seen.append(a) or a[11].shape[0])
    paper.run(1, "antsm", duration=0.01)
    monkeypatch.undo()
    return seen[0]


def test_nothing_is_forked_where_forking_is_unsafe_or_with_one_cpu(monkeypatch):
    args = _paper_args(monkeypatch)
    calls = []
    monkeypatch.setattr(_compile_ahead, "controller_tree", calls.append)
    monkeypatch.setattr(_compile_ahead, "plant_tree", calls.append)
    monkeypatch.setattr(_fork, "fork_unsafe_reason", lambda: "2 other Python thread(s)")
    assert not _compile_ahead.compile_ahead(args)
    monkeypatch.setattr(_fork, "fork_unsafe_reason", lambda: None)
    monkeypatch.setattr(_fork, "available_cpus", lambda: 1)
    assert not _compile_ahead.compile_ahead(args)
    assert calls == []


@pytest.mark.skipif(not FORKS, reason="forks: Linux, 2 CPUs")
def test_a_failing_tree_costs_nothing_but_its_time(monkeypatch):
    args = _paper_args(monkeypatch)
    seen = []

    def boom(loop_args):
        seen.append(sorted(loop_args)[:3])
        raise RuntimeError("a compile error")

    monkeypatch.setattr(_fork, "fork_unsafe_reason", lambda: None)
    monkeypatch.setattr(_compile_ahead, "controller_tree", boom)
    monkeypatch.setattr(_compile_ahead, "plant_tree", boom)  # in the child: exits 1
    forked = []
    fork = os.fork
    monkeypatch.setattr(os, "fork", lambda: forked.append(fork()) or forked[-1])
    assert _compile_ahead.compile_ahead(args)
    monkeypatch.setattr(os, "fork", fork)
    assert seen == [["M_bar", "act_delay", "array_path"]]  # the loop's arguments, by name
    with pytest.raises(ChildProcessError):
        os.waitpid(forked[0], os.WNOHANG)  # the child was reaped


@pytest.mark.skipif(not FORKS, reason="forks: Linux, 2 CPUs")
def test_an_interrupt_while_compiling_kills_the_child_at_once(monkeypatch):
    args = _paper_args(monkeypatch)
    forked = []
    fork = os.fork

    def interrupted(loop_args):
        raise KeyboardInterrupt

    def sleeps(loop_args):
        time.sleep(30)

    monkeypatch.setattr(_fork, "fork_unsafe_reason", lambda: None)
    monkeypatch.setattr(_compile_ahead, "controller_tree", interrupted)
    monkeypatch.setattr(_compile_ahead, "plant_tree", sleeps)
    monkeypatch.setattr(os, "fork", lambda: forked.append(fork()) or forked[-1])
    with pytest.raises(KeyboardInterrupt):
        _compile_ahead.compile_ahead(args)
    monkeypatch.setattr(os, "fork", fork)
    with pytest.raises(ChildProcessError):
        os.waitpid(forked[0], os.WNOHANG)  # killed and reaped, not waited for


@pytest.mark.skipif(not FORKS, reason="forks")
def test_a_child_that_outlives_the_timeout_is_killed_and_reaped(monkeypatch):
    pid = os.fork()
    if pid == 0:
        time.sleep(30)
        os._exit(0)
    monkeypatch.setattr(_compile_ahead, "CHILD_TIMEOUT", 0.05)
    _compile_ahead._reap(pid)
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


def test_simulate_compiles_ahead_once_per_specialisation_of_the_loop_when_cold(monkeypatch):
    import tdcontrol as tc

    names = _compile_ahead._LOOP_PARAMS
    path = slice(names.index("sine_path"), names.index("general") + 1)
    calls = []
    monkeypatch.setattr(closed_loop, "_AHEAD_TRIED", set())
    monkeypatch.setattr(_compile_notice, "is_cold", lambda d, args=None: True)
    monkeypatch.setattr(_compile_ahead, "compile_ahead", lambda args: calls.append(args[path]))
    paper.run(1, "antsm", duration=0.01)
    paper.run(2, "ntsm", duration=0.01)   # the same step: checked once
    paper.run(1, "pid", duration=0.01)    # the general step on the paper's arm
    # The other plant paths (a step in the disturbance), checked once too.
    for _ in range(2):
        tc.simulate(tc.TwoLinkArm(), tc.ANTSM(), paper.trajectory(1), duration=0.01,
                    disturbance=tc.SineDisturbance() + tc.StepDisturbance(0.005, [0.1, 0.0]))
    assert calls == [(True, None, None, None, None), (True, None, None, None, True),
                     (None, True, False, False, True)]
