"""A first run that explains itself: with an empty numba cache the progress display says that
the simulation kernels are being compiled (once per install), and the warm path reads
nothing."""

from __future__ import annotations

import io

import numba
import pytest
from numba.core import caching

import tdcontrol as tc
from tdcontrol import _progress
from tdcontrol._progress import COMPILING, ProgressBar
from tdcontrol.simulation import _compile_notice, _loop


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def fresh(monkeypatch):
    """No kernel checked yet in this process, and no bar listening."""
    monkeypatch.setattr(_compile_notice, "_checked", set())
    monkeypatch.setattr(_progress, "_current", None)


def _square(x):
    return x * x


def test_a_kernel_with_an_empty_cache_is_cold_and_warm_once_compiled(tmp_path, monkeypatch):
    # numba's own locator honours NUMBA_CACHE_DIR (config.CACHE_DIR): an empty folder
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    kernel = numba.njit(cache=True)(_square)
    assert str(tmp_path) in kernel._cache._cache_path
    assert _compile_notice.is_cold(kernel)
    assert kernel(3.0) == 9.0  # compiles (a trivial function: fast) and writes the cache
    assert not _compile_notice.is_cold(kernel)  # compiled in this process
    again = numba.njit(cache=True)(_square)  # a new process would see the index
    assert not again.overloads and not _compile_notice.is_cold(again)


def test_a_stale_index_counts_as_cold(tmp_path):
    index = caching.IndexDataCacheFile(str(tmp_path), "k-1.py311", source_stamp=(1.0, 10))
    index.save(("sig",), b"data")
    fake = type("D", (), {"overloads": {}})()
    fake._cache = type("C", (), {})()
    fake._cache._cache_file = index
    assert not _compile_notice.is_cold(fake)
    fake._cache._cache_file = caching.IndexDataCacheFile(str(tmp_path), "k-1.py311",
                                                         source_stamp=(2.0, 10))  # edited
    assert _compile_notice.is_cold(fake)


def test_unknown_internals_never_announce():
    assert not _compile_notice.is_cold(object())


def test_the_bar_says_it_is_compiling_and_the_next_step_clears_it(fresh, monkeypatch):
    term = FakeTerminal()
    bar = ProgressBar(term, unit="runs")
    bar("robots", 0, 5, "panda")
    monkeypatch.setattr(_compile_notice, "is_cold", lambda d: True)
    assert _compile_notice.before_call(_loop.run_loop)
    text = COMPILING.format(seconds=_compile_notice.SECONDS["simulate_run_fx"])
    assert text == "compiling the simulation kernels, once per install: about 10 s"
    line = term.getvalue().split("\r")[-1]
    assert line.startswith("robots") and "0/5" in line and text in line
    assert len(line.rstrip()) <= 110
    assert not _compile_notice.before_call(_loop.run_loop)  # once per kernel and process
    bar("robots", 1, 5, "panda")
    last = term.getvalue().split("\r")[-1]
    assert "compiling" not in last and "1/5" in last
    bar.close()


def test_off_a_terminal_the_notice_is_a_line_of_its_own(fresh, monkeypatch):
    log = io.StringIO()
    bar = ProgressBar(log, tty_only=False)
    monkeypatch.setattr(_compile_notice, "is_cold", lambda d: True)
    assert _compile_notice.before_call(_loop.run_loop, seconds=12.4)
    assert log.getvalue() == COMPILING.format(seconds=12) + "\n"
    bar.close()


def test_without_a_drawing_bar_nothing_is_read(fresh, monkeypatch):
    def boom(dispatcher):
        raise AssertionError("the cache index was read on the warm path")

    monkeypatch.setattr(_compile_notice, "is_cold", boom)
    assert not _compile_notice.before_call(_loop.run_loop)  # no bar at all
    ProgressBar(io.StringIO())  # not a terminal: disabled, not listening
    assert not _compile_notice.before_call(_loop.run_loop)
    quiet = ProgressBar(FakeTerminal(), enabled=False)  # --quiet
    assert not _compile_notice.before_call(_loop.run_loop)
    del quiet


def test_simulate_tells_the_drawing_bar_before_its_compiled_loop(fresh, monkeypatch):
    term = FakeTerminal()
    bar = ProgressBar(term, unit="samples")
    seen = []
    monkeypatch.setattr(_compile_notice, "is_cold", lambda d, args=None: seen.append(d) or True)
    tc.simulate(tc.paper.arm(), tc.paper.controller("antsm"), tc.paper.trajectory(1),
                duration=0.05, progress=lambda done, total: bar("simulate", done, total))
    assert seen == [_loop.run_loop]
    assert "compiling the simulation kernels" in term.getvalue()
    assert term.getvalue().rstrip().split("\r")[-1].startswith("simulating")
    bar.close()


def test_a_batch_tells_it_too(fresh, monkeypatch):
    from tdcontrol.simulation import batch as batch_mod

    bar = ProgressBar(FakeTerminal())
    seen = []
    monkeypatch.setattr(_compile_notice, "is_cold",
                        lambda d, args=None: seen.append(d) or False)
    batch_mod.simulate_batch(tc.paper.arm(), tc.paper.controller("antsm"),
                             tc.paper.trajectory(1), duration=0.05, seed=[1, 2])
    assert seen == [batch_mod._batch_kernel]
    bar.close()


def test_the_real_fused_loop_is_warm_after_a_run():
    tc.simulate(tc.paper.arm(), tc.paper.controller("antsm"), tc.paper.trajectory(1),
                duration=0.02)
    assert not _compile_notice.is_cold(_loop.run_loop)


def test_coldness_is_per_specialisation_when_the_arguments_are_given(tmp_path, monkeypatch):
    """The fused loop is specialised on its plant path's types: with the paper's path cached,
    a run on another path still compiles, and the notice says so."""
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    kernel = numba.njit(cache=True)(_square)
    assert kernel(3.0) == 9.0  # float64 compiled and cached
    assert not _compile_notice.is_cold(kernel, (2.0,))
    assert _compile_notice.is_cold(kernel, (2,))  # int64: not compiled, not in the index
    again = numba.njit(cache=True)(_square)  # as a new process sees the index
    assert not _compile_notice.is_cold(again, (2.0,))
    assert _compile_notice.is_cold(again, (2,))
    assert not _compile_notice.is_cold(again)  # without arguments: the kernel has an entry


def test_simulate_asks_for_its_own_specialisation(fresh, monkeypatch):
    bar = ProgressBar(FakeTerminal(), unit="samples")
    seen = []
    monkeypatch.setattr(_compile_notice, "is_cold",
                        lambda d, args=None: seen.append((d, args)) or False)
    traj = tc.paper.trajectory(1)
    for disturbance in (tc.SineDisturbance(), tc.SineDisturbance() + tc.StepDisturbance(0.1, 1.0)):
        tc.simulate(tc.paper.arm(), tc.paper.controller("antsm"), traj, duration=0.02,
                    disturbance=disturbance, progress=lambda d, t: bar("simulate", d, t))
    assert [d for d, _ in seen] == [_loop.run_loop] * 2  # asked again for the second path
    paths = [args[29:33] for _, args in seen]
    assert paths == [(True, None, None, None), (None, True, False, False)]
    bar.close()


def test_the_notice_quotes_the_time_of_the_specialisation_it_waits_for(fresh, monkeypatch):
    log = io.StringIO()
    bar = ProgressBar(log, tty_only=False)
    monkeypatch.setattr(_compile_notice, "is_cold", lambda d, args=None: True)
    tc.simulate(tc.paper.arm(), tc.paper.controller("antsm"), tc.paper.trajectory(1),
                duration=0.02, disturbance=tc.StepDisturbance(0.1, 1.0),
                progress=lambda d, t: bar("simulate", d, t))
    seconds = _compile_notice.SECONDS["simulate_run_fx_other_paths"]
    assert seconds > _compile_notice.SECONDS["simulate_run_fx"]
    assert COMPILING.format(seconds=seconds) in log.getvalue()
    bar.close()
