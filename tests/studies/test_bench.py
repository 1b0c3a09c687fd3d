"""The bench's compile section: what it runs with which cache, and how it reads the numbers
(the subprocesses themselves are replaced: a cold cache costs minutes)."""

from tdcontrol.studies import bench


def test_compile_section_runs_cold_then_warm_in_one_cache_and_reports_the_difference(monkeypatch):
    calls = []

    def fake_python(script, args, env):
        calls.append((script, list(args), dict(env)))
        if script is bench._REPRODUCE_SCRIPT:
            return {"wall_s": 95.0 if str(args[0]).endswith("cold") else 7.5}
        first = len([c for c in calls if c[0] is bench._COMPILE_SCRIPT]) == 1
        return {"import_s": 0.5, "first_run_s": 80.0 if first else 0.4,
                "first_batch_s": 20.0 if first else 0.1}

    monkeypatch.setattr(bench, "_python", fake_python)
    lines = []
    out = bench.bench_compile(True, lines.append)

    compile_calls = [c for c in calls if c[0] is bench._COMPILE_SCRIPT]
    reproduce_calls = [c for c in calls if c[0] is bench._REPRODUCE_SCRIPT]
    assert len(compile_calls) == 2 and len(reproduce_calls) == 2
    # cold then warm, each pair in one cache of its own
    assert compile_calls[0][2] == compile_calls[1][2]
    assert reproduce_calls[0][2] == reproduce_calls[1][2]
    assert reproduce_calls[0][2]["NUMBA_CACHE_DIR"] != compile_calls[0][2]["NUMBA_CACHE_DIR"]
    assert str(reproduce_calls[0][1][0]).endswith("cold")
    assert out["ratio_first_run"] == 200.0
    assert out["ratio_first_batch"] == 200.0
    assert out["reproduce"] == {"cold_s": 95.0, "warm_s": 7.5, "compile_s": 87.5}
    assert "tdcontrol reproduce 95.0 s with an empty cache, 7.5 s with a warm one: 87.5 s" \
        in lines[-1]


def test_quick_compile_section_skips_the_batch_and_the_reproduce(monkeypatch):
    calls = []

    def fake_python(script, args, env):
        calls.append(script)
        return {"import_s": 0.5, "first_run_s": 10.0 if len(calls) == 1 else 0.5}

    monkeypatch.setattr(bench, "_python", fake_python)
    out = bench.bench_compile(False, lambda line: None)
    assert calls == [bench._COMPILE_SCRIPT] * 2
    assert "reproduce" not in out and out["ratio_first_run"] == 20.0
